"""Wavefront OBJ text of the scene's simple meshes (abdominal wall, cannulas, instrument, background).

Why hand-made meshes with many small triangles: TinyRenderer's cost is the bounding box of
every triangle, so a long or large triangle costs a whole frame; these meshes keep
triangles short, skip what is never seen, and wind faces outward (back faces are culled).
The text is cached on disk (``cached_obj``) because pybullet loads meshes from files.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from sim import textures


def wall_obj(cx: float, cy: float, half: float, z: float, thickness: float,
              holes: Sequence[tuple[float, float]], hole_r: float) -> str:
    """Slab (top and bottom faces) with square-ish holes; fine cells only near the holes."""
    def edges(c: float, hs: Sequence[float]) -> np.ndarray:
        e = list(np.linspace(c - half, c + half, 11))
        for h in hs:
            e += list(np.arange(h - 2.5 * hole_r, h + 2.5 * hole_r + 1e-9, hole_r / 2))
        e = np.unique(np.round(np.clip(e, c - half, c + half), 6))
        return e
    xe = edges(cx, [h[0] for h in holes])
    ye = edges(cy, [h[1] for h in holes])
    verts, faces = [], []
    for sgn in (+1.0, -1.0):
        zz = z + sgn * thickness / 2
        base = len(verts)
        for y in ye:
            for x in xe:
                verts.append((x, y, zz))
        nx = len(xe)
        for j in range(len(ye) - 1):
            for i in range(nx - 1):
                mx, my = 0.5 * (xe[i] + xe[i + 1]), 0.5 * (ye[j] + ye[j + 1])
                if any(math.hypot(mx - hx, my - hy) < hole_r for hx, hy in holes):
                    continue
                a, b = base + j * nx + i + 1, base + j * nx + i + 2
                c, d = base + (j + 1) * nx + i + 2, base + (j + 1) * nx + i + 1
                if sgn > 0:   # top face looks up, bottom face looks down (back faces are culled)
                    faces += [(a, b, c, 1), (a, c, d, 1)]
                else:
                    faces += [(a, c, b, 2), (a, d, c, 2)]
    lines = [f"v {x:.6f} {y:.6f} {zz:.6f}" for x, y, zz in verts]
    lines += ["vt 0 0", "vn 0 0 1", "vn 0 0 -1"]
    lines += [f"f {a}/1/{n} {b}/1/{n} {c}/1/{n}" for a, b, c, n in faces]
    return "\n".join(lines) + "\n"


def tube_obj(radius: float, length: float, segments: int = 24) -> str:
    """Open cylinder along z, centred at the origin (both faces drawn by the renderer)."""
    lines = []
    for k in range(segments):
        a = 2 * math.pi * k / segments
        for z in (-length / 2, length / 2):
            lines.append(f"v {radius * math.cos(a):.6f} {radius * math.sin(a):.6f} {z:.6f}")
    for k in range(segments):
        a = 2 * math.pi * k / segments
        lines.append(f"vn {math.cos(a):.5f} {math.sin(a):.5f} 0")
    lines.append("vt 0 0")
    for k in range(segments):
        k2 = (k + 1) % segments
        a0, a1, b0, b1 = 2 * k + 1, 2 * k + 2, 2 * k2 + 1, 2 * k2 + 2
        lines.append(f"f {a0}/1/{k + 1} {b0}/1/{k2 + 1} {b1}/1/{k2 + 1}")
        lines.append(f"f {a0}/1/{k + 1} {b1}/1/{k2 + 1} {a1}/1/{k + 1}")
    return "\n".join(lines) + "\n"


def capped_tube_obj(radius: float, length: float, ring_step: float = 0.006, sides: int = 16) -> str:
    """Tube along -z from z = 0 (distal end) to z = -length, both ends capped.

    Short rings on purpose: TinyRenderer's cost is the bounding box of every
    triangle, and one long side triangle of a 0.36 m cylinder costs a whole frame.
    Faces wind outward (TinyRenderer culls back faces).
    """
    n_rings = max(2, int(math.ceil(length / ring_step)) + 1)
    zs = np.linspace(-length, 0.0, n_rings)  # increasing z
    lines = []
    for z in zs:
        for k in range(sides):
            a = 2 * math.pi * k / sides
            lines.append(f"v {radius * math.cos(a):.6f} {radius * math.sin(a):.6f} {z:.6f}")
    lines += ["v 0 0 0", f"v 0 0 {-length:.6f}"]
    c_top, c_bot = n_rings * sides + 1, n_rings * sides + 2
    for k in range(sides):
        a = 2 * math.pi * k / sides
        lines.append(f"vn {math.cos(a):.5f} {math.sin(a):.5f} 0")
    lines += ["vn 0 0 1", "vn 0 0 -1", "vt 0 0"]
    n_top, n_bot = sides + 1, sides + 2
    for i in range(n_rings - 1):
        for k in range(sides):
            k2 = (k + 1) % sides
            a0, a1 = i * sides + k + 1, (i + 1) * sides + k + 1
            b0, b1 = i * sides + k2 + 1, (i + 1) * sides + k2 + 1
            lines.append(f"f {a0}/1/{k + 1} {b0}/1/{k2 + 1} {b1}/1/{k2 + 1}")
            lines.append(f"f {a0}/1/{k + 1} {b1}/1/{k2 + 1} {a1}/1/{k + 1}")
    top = (n_rings - 1) * sides
    for k in range(sides):
        k2 = (k + 1) % sides
        lines.append(f"f {c_top}/1/{n_top} {top + k + 1}/1/{n_top} {top + k2 + 1}/1/{n_top}")
        lines.append(f"f {c_bot}/1/{n_bot} {k2 + 1}/1/{n_bot} {k + 1}/1/{n_bot}")
    return "\n".join(lines) + "\n"


def frame_obj(x0: float, x1: float, y0: float, y1: float, outer: float, z: float, cell: float = 0.05) -> str:
    """Coarse grid covering [x0-outer, x1+outer] x [y0-outer, y1+outer] minus the inner box.

    Small cells keep TinyRenderer's bounding boxes tight (off-screen cells cost nothing).
    """
    xs = np.unique(np.concatenate([np.arange(x0 - outer, x1 + outer + 1e-9, cell), [x0, x1]]))
    ys = np.unique(np.concatenate([np.arange(y0 - outer, y1 + outer + 1e-9, cell), [y0, y1]]))
    lines, faces = [], []
    nx = len(xs)
    for y in ys:
        for x in xs:
            lines.append(f"v {x:.6f} {y:.6f} {z:.6f}")
            lines.append(f"vt {x / 0.1:.5f} {y / 0.1:.5f}")
    lines.append("vn 0 0 1")
    for j in range(len(ys) - 1):
        for i in range(nx - 1):
            mx, my = 0.5 * (xs[i] + xs[i + 1]), 0.5 * (ys[j] + ys[j + 1])
            if x0 < mx < x1 and y0 < my < y1:
                continue
            a, b = j * nx + i + 1, j * nx + i + 2
            c, d = (j + 1) * nx + i + 2, (j + 1) * nx + i + 1
            faces.append(f"f {a}/{a}/1 {b}/{b}/1 {c}/{c}/1")
            faces.append(f"f {a}/{a}/1 {c}/{c}/1 {d}/{d}/1")
    return "\n".join(lines + faces) + "\n"


def cached_obj(name: str, key: str, make: Callable[[], str]) -> Path:
    """Path of the cached mesh ``<name>_<key>.obj``, written from ``make()`` on first use."""
    path = textures.cache_dir() / f"{name}_{key}.obj"
    if not path.exists():
        textures.atomic_write_bytes(path, make().encode())
    return path
