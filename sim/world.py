"""pybullet world of the laparoscope holder: arm + scope, abdomen, tissue, one instrument.

Why kinematic: the real ER7 Pro is driven by joint-velocity commands through its
controller, so the sim integrates commanded velocities (clamped to the URDF limits
like a velocity-controlled arm) instead of simulating dynamics. pybullet is used for
forward kinematics and TinyRenderer images only; everything runs in DIRECT mode on
its own client id, so several worlds can live in one process. No rclpy here.

Scene (world = robot base frame, metres):
* abdominal wall: a 20 mm slab centred on the trocar height with holes at the
  trocar and at the instrument port, each with a grey-blue cannula ring marker;
* tissue: a height field over a plane at ``tissue_z`` (default -0.085) made of
  overlapping organ-like lobes (relief up to ~14 mm), procedurally textured
  (sim/textures.py), covering 0.4 m x 0.4 m around the home view centre, framed by
  a plain background out to 0.6 m;
* instrument: a black shaft (5 mm radius) through its own fixed port, with a
  metallic grey clevis and two jaws (15 mm in all) at the distal end; it pivots about
  the port so that its tip follows the scenario (sim/scenario.py), or any tool path
  given with ``set_tool_path`` (sim/procedures.py: jaw opening, withdrawal out of the
  view, absence);
* optional second instrument (``WorldConfig.second_instrument`` or
  ``set_second_tool_path``) through a second port on the other side, same geometry.

A tool path is any object with ``tip_position(t) -> (3,)`` and ``phase(t) -> str``;
optionally ``jaw_opening_deg(t)`` (default 30 degrees) and ``present(t)`` (False: the
instrument is out of the abdomen and not drawn).

Run ``python -m sim.world --bench`` for render/step timings, ``--snapshot out.png
[--time T]`` for a picture of the view at time T with the arm at home.

Rendering cost (TinyRenderer, single thread) is per pixel of every triangle's
bounding box, so the meshes here use short triangles and no layer covers the view
twice; near-plane clipping is done by the renderer, zero-alpha bodies are skipped.
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pybullet as pb

from sim import render_camera, textures
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.description import DEFAULT_URDF, JOINT_NAMES, URDF_30DEG, ScopeGeometry, write_urdf
from sim.scenario import Scenario, make_scenario

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ROBOT_YAML = REPO_ROOT / "config" / "robot.yaml"
DEFAULT_CAMERA_YAML = REPO_ROOT / "config" / "camera.yaml"
_PREBUILT_URDF = {0.0: DEFAULT_URDF, 30.0: URDF_30DEG}

# Instrument colours (RGB 0..1; rendered values vary with shading, roughly x0.5..1.05).
SHAFT_RGBA = (0.07, 0.07, 0.08, 1.0)
JAW_RGBA = (0.66, 0.67, 0.70, 1.0)
CANNULA_RGBA = (0.55, 0.60, 0.70, 1.0)
WALL_RGB = (0.80, 0.55, 0.50)
BACKGROUND_RGB = (0.70, 0.30, 0.28)


# =========================================================================== config
@dataclass
class WorldConfig:
    """Everything needed to build a SimWorld (defaults = config/robot.yaml, camera.yaml)."""

    urdf_path: str | None = None              # None: the URDF matching view_angle_deg/scope_length
    joint_names: tuple[str, ...] = JOINT_NAMES
    initial_q: tuple[float, ...] = (0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0)
    trocar_xyz: tuple[float, float, float] = (0.65, 0.0, 0.15)
    lambda_initial: float = 0.55
    scope_length: float = 0.38
    camera: CameraModel = field(default_factory=CameraModel)
    scenario: str = "sweep"
    seed: int = 0
    view_angle_deg: float = 0.0
    # Frames (config/robot.yaml names).
    scope_base_frame: str = "scope_base"
    scope_tip_frame: str = "scope_tip"
    camera_frame: str = "camera_optical"
    # Scene.
    tissue_z: float = -0.085                  # base plane of the tissue (m, world z)
    tissue_seed: int = 0                      # organ layout and texture (independent of the path seed)
    tissue_half_size: float = 0.2             # m, tissue patch half width around the view centre
    tissue_grid: int = 100                    # cells per side of the tissue mesh
    texture_size: int = 2048                  # texels per side (0.2 mm/texel)
    wall_thickness: float = 0.02
    port_offset_xy: tuple[float, float] = (0.035, 0.15)  # instrument port, from the view centre (m)
    scenario_duration: float | None = None    # minimum scenario length (s), None: its default
    second_instrument: bool = False           # build the second instrument (and its port hole) at start
    second_port_offset_xy: tuple[float, float] = (0.08, -0.13)  # its port, from the view centre (m)
    light_falloff: bool = True                # endoscope-like light: near is bright, vignetting
    tissue_detail: float = 0.0                # fine mucosal grain amplitude (TissueSurface.texture_rgb); 0: off

    def resolved_urdf(self) -> Path:
        """Absolute URDF path; generated into the cache for non-standard scopes."""
        if self.urdf_path is not None:
            p = Path(self.urdf_path)
            return p if p.is_absolute() else REPO_ROOT / p
        va = float(self.view_angle_deg)
        if abs(self.scope_length - 0.38) < 1e-12 and va in _PREBUILT_URDF:
            return _PREBUILT_URDF[va]
        key = textures.cache_key(kind="urdf", va=va, L=self.scope_length)
        return write_urdf(textures.cache_dir() / f"er7pro_scope_{key}.urdf",
                          ScopeGeometry(shaft_length=self.scope_length, view_angle_deg=va))

    @classmethod
    def from_yaml(cls, robot_yaml: str | Path | None = None, camera_yaml: str | Path | None = None,
                  **overrides: Any) -> "WorldConfig":
        """Read the ROS-params files (``/**: ros__parameters: {...}``), then apply overrides.

        If ``view_angle_deg`` is overridden but ``urdf_path`` is not, the URDF is
        chosen to match the view angle (the robot.yaml one is for the 0-degree scope).
        """
        rp = _ros_params(robot_yaml or DEFAULT_ROBOT_YAML)
        cp = _ros_params(camera_yaml or DEFAULT_CAMERA_YAML)
        kw: dict[str, Any] = {"camera": CameraModel.from_params(cp)}
        if "urdf_path" in rp:
            kw["urdf_path"] = str(rp["urdf_path"])
        if "joint_names" in rp:
            kw["joint_names"] = tuple(str(n) for n in rp["joint_names"])
        if "initial_joint_positions" in rp:
            kw["initial_q"] = tuple(float(v) for v in rp["initial_joint_positions"])
        if "trocar_xyz" in rp:
            kw["trocar_xyz"] = tuple(float(v) for v in rp["trocar_xyz"])
        for key in ("lambda_initial", "scope_length", "view_angle_deg"):
            if key in rp:
                kw[key] = float(rp[key])
        for key, name in (("scope_base_frame", "scope_base_frame"), ("scope_tip_frame", "scope_tip_frame"),
                          ("camera_frame", "camera_frame")):
            if key in rp:
                kw[name] = str(rp[key])
        if "view_angle_deg" in overrides and "urdf_path" not in overrides:
            kw["urdf_path"] = None
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise TypeError(f"unknown WorldConfig fields: {sorted(unknown)}")
        kw.update(overrides)
        return cls(**kw)


def _ros_params(path: str | Path) -> dict[str, Any]:
    import yaml

    with open(path) as fh:
        doc = yaml.safe_load(fh) or {}
    for node in doc.values():  # "/**" or a node name
        if isinstance(node, Mapping) and "ros__parameters" in node:
            return dict(node["ros__parameters"])
    return dict(doc)


# =========================================================================== truth
@dataclass
class Truth:
    """Ground truth at one instant (world frame, metres, seconds)."""

    t: float
    q: np.ndarray                  # (7,) joint positions
    tool_tip_world: np.ndarray     # (3,) instrument tip (distal end of the jaws)
    tip_uv: np.ndarray             # (2,) its pixel (CameraModel.project convention)
    tip_in_view: bool              # on the image, in front of the lens, not hidden by tissue
    tip_depth: float               # m along the optical axis (negative: behind the camera)
    tip_occluded: bool             # tissue between the lens and the tip
    tool_axis_world: np.ndarray    # (3,) unit vector from the tip toward the port
    rcm_point: np.ndarray          # (3,) point of the scope shaft line closest to the trocar
    trocar: np.ndarray             # (3,)
    rcm_error_mm: float            # distance trocar - shaft line (mm)
    lambda_ratio: float            # (p_rcm - p_i) . (p_tip - p_i) / |p_tip - p_i|^2
    camera_pose: tuple[np.ndarray, np.ndarray]  # position (3,), quaternion xyzw (4,)
    camera_tissue_clearance: float  # m, lens height above the tissue surface (< 0: inside tissue)
    phase: str                     # scenario segment kind at t
    tool_present: bool = True      # primary instrument inside the abdomen (path's ``present``)
    second_tip_world: np.ndarray | None = None  # (3,) second instrument tip; None: no second instrument
    second_tip_uv: np.ndarray | None = None     # (2,) its pixel
    second_tip_in_view: bool = False
    second_present: bool = False


# =========================================================================== tissue geometry
class TissueSurface:
    """Analytic relief of the tissue: overlapping organ-like lobes on a plane.

    Lobe profile: flat top with rounded shoulders and a wobbly outline; lobes merge
    with a smooth maximum, so creases form where organs meet.
    """

    N_HARM = 4

    def __init__(self, centre_xy: Sequence[float], z0: float, half: float, seed: int) -> None:
        self.cx, self.cy = float(centre_xy[0]), float(centre_xy[1])
        self.z0, self.half = float(z0), float(half)
        rng = np.random.default_rng([int(seed), 7919])
        # One broad low lobe under the view centre (bowel/mesentery), others around it.
        specs = [(0.0, 0.0, 0.075, 0.055, 0.004, 1)]
        labels = [1, 2, 4, 3, 1, 4, 2, 1, 4, 3, 1, 2]
        for i, lab in enumerate(labels):
            ang = 2 * np.pi * i / len(labels) + rng.uniform(-0.4, 0.4)
            r = rng.uniform(0.04, 0.16)
            a = rng.uniform(0.04, 0.09)
            specs.append((r * np.cos(ang), r * np.sin(ang), a, a * rng.uniform(0.45, 0.9),
                          rng.uniform(0.005, 0.014) if lab != 3 else rng.uniform(0.003, 0.006), lab))
        s = np.array([sp[:5] for sp in specs], float)
        self.lx, self.ly, self.la, self.lb, self.lh = (s[:, i] for i in range(5))
        self.lab = np.array([sp[5] for sp in specs], int)
        n = len(specs)
        self.lth = rng.uniform(0, np.pi, n)
        self.harm_amp = rng.uniform(0.0, 0.09, (n, self.N_HARM)) / np.arange(1, self.N_HARM + 1) ** 0.5
        self.harm_ph = rng.uniform(0, 2 * np.pi, (n, self.N_HARM))
        self.smooth_k = 0.002  # m, width of the rounded creases

    @property
    def n_lobes(self) -> int:
        return len(self.lh)

    def contributions(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(n_lobes, ...) height of each lobe above the base plane at (x, y)."""
        x = np.asarray(x, np.float64)[None] - self.cx
        y = np.asarray(y, np.float64)[None] - self.cy
        sh = (-1,) + (1,) * (x.ndim - 1)
        dx, dy = x - self.lx.reshape(sh), y - self.ly.reshape(sh)
        c, s = np.cos(self.lth).reshape(sh), np.sin(self.lth).reshape(sh)
        U = (c * dx + s * dy) / self.la.reshape(sh)
        V = (-s * dx + c * dy) / self.lb.reshape(sh)
        rr = np.sqrt(U * U + V * V) + 1e-12
        z = (U + 1j * V) / rr          # e^{i phi}: harmonics without arctan2/cos
        zm = z * z
        wob = np.ones_like(rr)
        for m in range(self.N_HARM):
            coef = (self.harm_amp[:, m] * np.exp(1j * self.harm_ph[:, m])).reshape(sh)
            wob += (coef * zm).real
            zm = zm * z
        r = rr / wob
        tt = np.clip((1.0 - r) / 0.45, 0.0, 1.0)  # 0 at the outline, 1 on the plateau
        prof = tt * tt * (3.0 - 2.0 * tt)
        return self.lh.reshape(sh) * prof

    def _smax(self, c: np.ndarray) -> np.ndarray:
        out = c[0]
        k = self.smooth_k
        for i in range(1, c.shape[0]):
            b = c[i]
            h = np.maximum(k - np.abs(out - b), 0.0) / k
            out = np.maximum(out, b) + h * h * k * 0.25
        return out

    def relief(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = self.contributions(x, y)
        return self._smax(np.concatenate([c, np.zeros((1,) + c.shape[1:])], axis=0))

    def height(self, x: float | np.ndarray, y: float | np.ndarray) -> float | np.ndarray:
        """World z of the tissue surface at (x, y) (the base plane outside the patch)."""
        z = self.z0 + self.relief(np.asarray(x, float), np.asarray(y, float))
        return float(z) if np.ndim(z) == 0 else z

    def bounds(self) -> tuple[float, float, float, float]:
        return self.cx - self.half, self.cx + self.half, self.cy - self.half, self.cy + self.half

    # ------------------------------------------------------------------ assets
    def texture_rgb(self, size: int, seed: int) -> np.ndarray:
        """Texture in OBJ layout: row r <-> y = y1 - (r + .5) L/size, col c <-> x = x0 + (c + .5) L/size."""
        import cv2

        x0, x1, y0, y1 = self.bounds()
        L = x1 - x0
        # The lobe fields are smooth: evaluate them on a coarse grid and upsample.
        n_c = min(size, 512)
        g = (np.arange(n_c) + 0.5) / n_c * L
        X, Y = np.meshgrid(x0 + g, y1 - g)
        c_coarse = self.contributions(X, Y).astype(np.float32)
        n_lab = max(textures.TISSUE_COLOURS) + 1
        labs = np.concatenate([[0], self.lab])
        w = np.zeros((n_lab, size, size), np.float32)
        crease = np.zeros((size, size), np.float32)
        c_full = np.stack([cv2.resize(ci, (size, size), interpolation=cv2.INTER_CUBIC) for ci in c_coarse])
        np.maximum(c_full, 0.0, out=c_full)
        for r0 in range(0, size, 256):  # row chunks keep the memory small
            c = c_full[:, r0:r0 + 256]
            # Soft class weights; the background (label 0) competes with a small constant.
            scores = np.concatenate([np.full((1,) + c.shape[1:], 0.0008, np.float32), c], axis=0)
            e = np.exp((scores - scores.max(axis=0, keepdims=True)) / 0.0006)
            e /= e.sum(axis=0, keepdims=True)
            for i, lab in enumerate(labs):
                w[lab, r0:r0 + 256] += e[i]
            srt = np.sort(np.concatenate([c, np.zeros((1,) + c.shape[1:], np.float32)], axis=0), axis=0)
            c1, c2 = srt[-1], srt[-2]
            near = np.clip(1.0 - np.abs(c1 - c2) / 0.0015, 0.0, 1.0)
            foot = np.clip((c1 - 0.0003) / 0.0012, 0.0, 1.0)
            crease[r0:r0 + 256] = (near * foot) ** 1.5
        return textures.tissue_texture(w, crease, seed, L)

    def obj_text(self, n: int) -> str:
        """Wavefront OBJ of the height field: n x n cells, uv over the patch, analytic-ish normals."""
        x0, x1, y0, y1 = self.bounds()
        xs, ys = np.linspace(x0, x1, n + 1), np.linspace(y0, y1, n + 1)
        X, Y = np.meshgrid(xs, ys)  # row i <-> y index
        Z = self.height(X, Y)
        e = 1e-4
        zx = (self.height(X + e, Y) - self.height(X - e, Y)) / (2 * e)
        zy = (self.height(X, Y + e) - self.height(X, Y - e)) / (2 * e)
        N = np.stack([-zx, -zy, np.ones_like(zx)], axis=-1)
        N /= np.linalg.norm(N, axis=-1, keepdims=True)
        U = (X - x0) / (x1 - x0)
        V = (Y - y0) / (y1 - y0)
        lines = ["# lapcam tissue height field"]
        lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in zip(X.ravel(), Y.ravel(), Z.ravel())]
        lines += [f"vt {a:.6f} {b:.6f}" for a, b in zip(U.ravel(), V.ravel())]
        lines += [f"vn {a:.5f} {b:.5f} {c:.5f}" for a, b, c in N.reshape(-1, 3)]
        idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1) + 1
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        for i, j, k, m in zip(a, b, c, d):
            lines.append(f"f {i}/{i}/{i} {j}/{j}/{j} {k}/{k}/{k}")
            lines.append(f"f {i}/{i}/{i} {k}/{k}/{k} {m}/{m}/{m}")
        return "\n".join(lines) + "\n"


def _tissue_detail(rgb: np.ndarray, seed: int, extent_m: float, amount: float) -> np.ndarray:
    """Multiply a tissue texture by 1 + amount * (fine fractal noise at ~1-2 mm scale).

    The mucosal grain real tissue shows at close range. Without it the procedural texture
    has large smooth patches that are textureless at working distance, and a
    texture-persistence lens-contamination detector (view_quality) flags them as soon as
    the camera holds still (measured: S_cont 0.2-0.34 on clean frames; 0.02 with 8 %).
    """
    size = rgb.shape[0]
    rng = np.random.default_rng([int(seed), 6151])
    n = textures.fbm((size, size), rng, base_cells=max(4, int(extent_m / 0.0016)), octaves=2)
    return np.clip(rgb.astype(np.float32) * (1.0 + float(amount) * n)[..., None], 0, 255).astype(np.uint8)


# =========================================================================== small meshes
def _wall_obj(cx: float, cy: float, half: float, z: float, thickness: float,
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


def _tube_obj(radius: float, length: float, segments: int = 24) -> str:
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


def _capped_tube_obj(radius: float, length: float, ring_step: float = 0.006, sides: int = 16) -> str:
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


def _frame_obj(x0: float, x1: float, y0: float, y1: float, outer: float, z: float, cell: float = 0.05) -> str:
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


def _source_hash() -> str:
    """Hash of the code that generates cached assets: editing it invalidates the cache."""
    import inspect

    src = inspect.getsource(textures) + inspect.getsource(TissueSurface)
    return textures.cache_key(src=src)


def _cached_text(name: str, key: str, make) -> Path:
    path = textures.cache_dir() / f"{name}_{key}.obj"
    if not path.exists():
        textures.atomic_write_bytes(path, make().encode())
    return path


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """3x3 rotation -> quaternion (x, y, z, w)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def _matrix_from_quat(q: Sequence[float]) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class _StaticPath:
    """A tool that stays where it is (default path of the second instrument)."""

    def __init__(self, p: np.ndarray) -> None:
        self.p = np.asarray(p, float)

    def tip_position(self, t: float) -> np.ndarray:
        return self.p.copy()

    def phase(self, t: float) -> str:
        return "dwell"


# =========================================================================== world
class SimWorld:
    """The simulated arm, scope camera and scene; see the module docstring."""

    # Instrument geometry (m).
    SHAFT_RADIUS = 0.005
    SHAFT_LENGTH = 0.36
    CLEVIS_LENGTH = 0.006
    CLEVIS_RADIUS = 0.0042
    JAW_LENGTH = 0.009
    JAW_OPENING_DEG = 30.0

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg = cfg or WorldConfig()
        self.camera = cfg.camera
        self._cid = pb.connect(pb.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet could not connect (DIRECT)")
        self._closed = False
        try:
            self._build()
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        cfg, cid = self.cfg, self._cid
        urdf = cfg.resolved_urdf()
        self.robot = pb.loadURDF(str(urdf), useFixedBase=True, physicsClientId=cid)
        joints, links = {}, {}
        for j in range(pb.getNumJoints(self.robot, physicsClientId=cid)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=cid)
            joints[info[1].decode()] = (j, info)
            links[info[12].decode()] = j
        missing = [n for n in cfg.joint_names if n not in joints]
        if missing:
            raise ValueError(f"joints {missing} not in {urdf}")
        self._jidx = [joints[n][0] for n in cfg.joint_names]
        self.lower = np.array([joints[n][1][8] for n in cfg.joint_names])
        self.upper = np.array([joints[n][1][9] for n in cfg.joint_names])
        self.velocity_limits = np.array([joints[n][1][11] for n in cfg.joint_names])
        self.link_index = links
        for name in (cfg.scope_base_frame, cfg.scope_tip_frame, cfg.camera_frame):
            if name not in links:
                raise ValueError(f"frame {name!r} not in {urdf}")
        self._check_view_angle()

        q0 = np.asarray(cfg.initial_q, float)
        if q0.shape != (len(self._jidx),):
            raise ValueError(f"initial_q has {q0.size} values, expected {len(self._jidx)}")
        if np.any(q0 < self.lower) or np.any(q0 > self.upper):
            raise ValueError("initial_q outside the joint limits")
        self._q = q0.copy()
        self._qdot = np.zeros_like(q0)
        self._t = 0.0
        self.rejected_commands = 0
        self.saturated_commands = 0
        self._write_q()
        self.trocar = np.asarray(cfg.trocar_xyz, float)

        # View centre on tissue (scenario anchor): the home camera axis meets the tissue
        # base plane. The tissue patch is centred where the home *shaft* axis meets it,
        # so 0- and 30-degree scopes look at the same abdomen.
        self.anchor = self._axis_hit(self.camera_pose_matrix(), cfg.tissue_z)
        p_t, q_t = self.link_pose(cfg.scope_tip_frame)
        T_tip = np.eye(4)
        T_tip[:3, :3], T_tip[:3, 3] = _matrix_from_quat(q_t), p_t
        centre = self._axis_hit(T_tip, cfg.tissue_z)
        self.tissue = TissueSurface(centre[:2], cfg.tissue_z, cfg.tissue_half_size, cfg.tissue_seed)
        self.port = np.array([self.anchor[0] + cfg.port_offset_xy[0], self.anchor[1] + cfg.port_offset_xy[1],
                              self.trocar[2]])
        self.port2 = np.array([self.anchor[0] + cfg.second_port_offset_xy[0],
                               self.anchor[1] + cfg.second_port_offset_xy[1], self.trocar[2]])
        self.second_path: Any = None
        self.second_bodies: tuple[int, ...] = ()
        self._build_scene()
        self.scenario: Scenario = make_scenario(cfg.scenario, cfg.seed, self.anchor, self.tissue.height,
                                                cfg.scenario_duration)
        if cfg.second_instrument:
            self._build_second_instrument()
        self._update_instrument()

    @staticmethod
    def _axis_hit(T: np.ndarray, z: float) -> np.ndarray:
        """Where the z axis of pose T meets the plane of height z."""
        c, f = T[:3, 3], T[:3, 2]
        if f[2] > -1e-3:
            raise ValueError("home camera/scope does not look down at the tissue plane")
        return c + (z - c[2]) / f[2] * f

    def _check_view_angle(self) -> None:
        """The camera_optical tilt in the URDF must match cfg.view_angle_deg."""
        tip = self.link_pose(self.cfg.scope_tip_frame)[1]
        cam = self.link_pose(self.cfg.camera_frame)[1]
        zt, zc = _matrix_from_quat(tip)[:, 2], _matrix_from_quat(cam)[:, 2]
        ang = math.degrees(math.acos(float(np.clip(zt @ zc, -1, 1))))
        if abs(ang - abs(self.cfg.view_angle_deg)) > 0.1:
            raise ValueError(f"URDF camera is tilted {ang:.2f} deg but view_angle_deg = {self.cfg.view_angle_deg}")

    def _body(self, vs: int, pos: Sequence[float] = (0, 0, 0), orn: Sequence[float] = (0, 0, 0, 1)) -> int:
        return pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vs,
                                  basePosition=list(pos), baseOrientation=list(orn), physicsClientId=self._cid)

    def _mesh_body(self, path: Path, rgba: Sequence[float], texture: Path | None = None,
                   pos: Sequence[float] = (0, 0, 0), orn: Sequence[float] = (0, 0, 0, 1)) -> int:
        vs = pb.createVisualShape(pb.GEOM_MESH, fileName=str(path), rgbaColor=list(rgba),
                                  specularColor=[0.25, 0.22, 0.22], physicsClientId=self._cid)
        if vs < 0:
            raise RuntimeError(f"could not load mesh {path}")
        body = self._body(vs, pos, orn)
        if texture is not None:
            tex = pb.loadTexture(str(texture), physicsClientId=self._cid)
            pb.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=list(rgba), physicsClientId=self._cid)
        return body

    def _build_scene(self) -> None:
        cfg, ts = self.cfg, self.tissue
        tkey = textures.cache_key(kind="tissue", c=[round(ts.cx, 6), round(ts.cy, 6)], z=ts.z0, h=ts.half,
                                  seed=cfg.tissue_seed, code=_source_hash())
        if cfg.tissue_detail > 0.0:
            import inspect

            tex = textures.cached_png(
                "tissue_tex", textures.cache_key(k=tkey, n=cfg.texture_size, detail=round(cfg.tissue_detail, 4),
                                                 dcode=textures.cache_key(src=inspect.getsource(_tissue_detail))),
                lambda: _tissue_detail(ts.texture_rgb(cfg.texture_size, cfg.tissue_seed), cfg.tissue_seed,
                                       2.0 * ts.half, cfg.tissue_detail))
        else:
            tex = textures.cached_png("tissue_tex", textures.cache_key(k=tkey, n=cfg.texture_size),
                                      lambda: ts.texture_rgb(cfg.texture_size, cfg.tissue_seed))
        mesh = _cached_text("tissue", textures.cache_key(k=tkey, n=cfg.tissue_grid),
                            lambda: ts.obj_text(cfg.tissue_grid))
        self.tissue_body = self._mesh_body(mesh, (1, 1, 1, 1), tex)

        x0, x1, y0, y1 = ts.bounds()
        bg = _cached_text("background", textures.cache_key(b=[round(v, 6) for v in (x0, x1, y0, y1)], z=ts.z0),
                          lambda: _frame_obj(x0, x1, y0, y1, 0.4, ts.z0))
        bg_tex = textures.cached_png("background_tex", textures.cache_key(c=BACKGROUND_RGB),
                                     lambda: textures.plain_texture(256, BACKGROUND_RGB, 1, 0.2))
        self.background_body = self._mesh_body(bg, (1, 1, 1, 1), bg_tex)

        holes = [(float(self.trocar[0]), float(self.trocar[1])), (float(self.port[0]), float(self.port[1]))]
        if cfg.second_instrument:
            holes.append((float(self.port2[0]), float(self.port2[1])))
        wc = 0.5 * (self.trocar[:2] + self.port[:2])
        wall = _cached_text("wall", textures.cache_key(c=list(wc.round(6)), z=float(self.trocar[2]), t=cfg.wall_thickness,
                                                       holes=[list(np.round(h, 6)) for h in holes]),
                            lambda: _wall_obj(float(wc[0]), float(wc[1]), 0.3, float(self.trocar[2]),
                                              cfg.wall_thickness, holes, 0.009))
        self.wall_body = self._mesh_body(wall, (*WALL_RGB, 1.0))
        tube = _cached_text("cannula", textures.cache_key(r=0.0065, L=cfg.wall_thickness + 0.01),
                            lambda: _tube_obj(0.0065, cfg.wall_thickness + 0.01))
        self.trocar_body = self._mesh_body(tube, CANNULA_RGBA, pos=self.trocar)
        self.port_body = self._mesh_body(tube, CANNULA_RGBA, pos=self.port)

        cid = self._cid
        shaft = _cached_text("shaft", textures.cache_key(r=self.SHAFT_RADIUS, L=self.SHAFT_LENGTH, code=_source_hash()),
                             lambda: _capped_tube_obj(self.SHAFT_RADIUS, self.SHAFT_LENGTH))
        clevis = _cached_text("clevis", textures.cache_key(r=self.CLEVIS_RADIUS, L=self.CLEVIS_LENGTH, code=_source_hash()),
                              lambda: _capped_tube_obj(self.CLEVIS_RADIUS, self.CLEVIS_LENGTH + 0.002, 0.002))
        shaft_vs = pb.createVisualShape(pb.GEOM_MESH, fileName=str(shaft), rgbaColor=list(SHAFT_RGBA),
                                        specularColor=[0.3, 0.3, 0.3], physicsClientId=cid)
        clevis_vs = pb.createVisualShape(pb.GEOM_MESH, fileName=str(clevis), rgbaColor=list(JAW_RGBA),
                                         specularColor=[0.8, 0.8, 0.8], physicsClientId=cid)
        jaw_vs = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.0014, 0.0011, self.JAW_LENGTH / 2],
                                      rgbaColor=list(JAW_RGBA), specularColor=[0.8, 0.8, 0.8], physicsClientId=cid)
        self._instrument_vs = (shaft_vs, clevis_vs, jaw_vs)
        self.shaft_body = self._body(shaft_vs)
        self.clevis_body = self._body(clevis_vs)
        self.jaw_bodies = (self._body(jaw_vs), self._body(jaw_vs))
        self.instrument_bodies = (self.shaft_body, self.clevis_body) + self.jaw_bodies

    def _build_second_instrument(self) -> None:
        if self.second_bodies:
            return
        shaft_vs, clevis_vs, jaw_vs = self._instrument_vs
        self.second_bodies = (self._body(shaft_vs), self._body(clevis_vs), self._body(jaw_vs), self._body(jaw_vs))
        self.instrument_bodies = self.instrument_bodies + self.second_bodies
        if self.second_path is None:
            # Default path: parked just above the tissue, to the side of the view centre.
            self.second_path = _StaticPath(np.array([self.anchor[0] - 0.01, self.anchor[1] - 0.025,
                                                     float(self.tissue.height(self.anchor[0] - 0.01,
                                                                              self.anchor[1] - 0.025)) + 0.004]))

    # ------------------------------------------------------------------ state
    @property
    def client_id(self) -> int:
        return self._cid

    @property
    def q(self) -> np.ndarray:
        return self._q.copy()

    @property
    def qdot(self) -> np.ndarray:
        """Joint velocities actually applied in the last step (after clamping)."""
        return self._qdot.copy()

    @property
    def t(self) -> float:
        return self._t

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.cfg.joint_names)

    def _write_q(self) -> None:
        for j, v in zip(self._jidx, self._q):
            pb.resetJointState(self.robot, j, float(v), physicsClientId=self._cid)

    def set_q(self, q: Sequence[float]) -> None:
        """Teleport the arm (clamped to the position limits); for tests and resets."""
        q = np.asarray(q, float).reshape(-1)
        if q.shape != self._q.shape or not np.all(np.isfinite(q)):
            raise ValueError("set_q needs finite joint positions for every joint")
        self._q = np.clip(q, self.lower, self.upper)
        self._qdot[:] = 0.0
        self._write_q()

    def step(self, dt: float, qdot_cmd: Sequence[float] | None = None) -> np.ndarray:
        """Advance by dt seconds under a joint-velocity command; returns the applied qdot.

        Like a velocity-controlled arm: each joint's velocity is clipped to its URDF
        limit, positions stop at the URDF limits. A command containing NaN/inf, or of
        the wrong length, is replaced by zeros (the arm holds) and counted in
        ``rejected_commands``; ``None`` means "no command" (hold, not counted).
        """
        dt = float(dt)
        if not math.isfinite(dt) or dt < 0.0:
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        n = self._q.size
        if qdot_cmd is None:
            qd = np.zeros(n)
        else:
            try:
                qd = np.asarray(qdot_cmd, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                qd = np.full(1, np.nan)
            if qd.shape != (n,) or not np.all(np.isfinite(qd)):
                self.rejected_commands += 1
                qd = np.zeros(n)
        qc = np.clip(qd, -self.velocity_limits, self.velocity_limits)
        if np.any(qc != qd):
            self.saturated_commands += 1
        q_new = np.clip(self._q + qc * dt, self.lower, self.upper)
        self._qdot = (q_new - self._q) / dt if dt > 0 else np.zeros(n)
        if np.any(q_new != self._q):
            self._q = q_new
            self._write_q()
        self._t += dt
        self._update_instrument()
        return self._qdot.copy()

    # ------------------------------------------------------------------ instrument
    def tool_tip(self, t: float | None = None) -> np.ndarray:
        return self.scenario.tip_position(self._t if t is None else t)

    def set_tool_path(self, path: Any) -> None:
        """Replace the primary instrument's path (see the module docstring for the protocol)."""
        if not (hasattr(path, "tip_position") and hasattr(path, "phase")):
            raise TypeError("a tool path needs tip_position(t) and phase(t)")
        self.scenario = path
        self._update_instrument()

    def set_second_tool_path(self, path: Any) -> None:
        """Give the second instrument a path (builds it if the config did not)."""
        if not hasattr(path, "tip_position"):
            raise TypeError("a tool path needs tip_position(t)")
        self.second_path = path
        self._build_second_instrument()
        self._update_instrument()

    @staticmethod
    def _path_present(path: Any, t: float) -> bool:
        f = getattr(path, "present", None)
        return True if f is None else bool(f(t))

    @classmethod
    def _path_jaw(cls, path: Any, t: float) -> float:
        f = getattr(path, "jaw_opening_deg", None)
        return cls.JAW_OPENING_DEG if f is None else float(f(t))

    def _update_instrument(self) -> None:
        t = self._t
        tip = self.tool_tip()
        self._tool_present = self._path_present(self.scenario, t)
        self._tip = tip
        self._tool_axis = self._pose_instrument((self.shaft_body, self.clevis_body) + self.jaw_bodies, tip, self.port,
                                                self._path_jaw(self.scenario, t), self._tool_present)
        if self.second_bodies:
            tip2 = np.asarray(self.second_path.tip_position(t), float)
            self._second_present = self._path_present(self.second_path, t)
            self._tip2 = tip2
            self._pose_instrument(self.second_bodies, tip2, self.port2, self._path_jaw(self.second_path, t),
                                  self._second_present)

    def _pose_instrument(self, bodies: Sequence[int], tip: np.ndarray, port: np.ndarray, jaw_deg: float,
                         present: bool) -> np.ndarray:
        """Place shaft, clevis and jaws so that the jaw tips meet at ``tip``; returns the tool axis."""
        shaft_body, clevis_body, jaw_a, jaw_b = bodies
        axis = port - tip                             # from the tip toward the port
        axis = axis / np.linalg.norm(axis)
        cid = self._cid
        if not present:
            # Out of the abdomen: park the bodies far above the wall (outside every view).
            far = (port + np.array([0.0, 0.0, 2.0])).tolist()
            for b in bodies:
                pb.resetBasePositionAndOrientation(b, far, [0, 0, 0, 1], physicsClientId=cid)
            return axis
        zt = -axis                                    # tool z points distally
        xt = np.cross([0.0, 0.0, 1.0], zt)
        xt = xt / np.linalg.norm(xt) if np.linalg.norm(xt) > 1e-6 else np.array([1.0, 0.0, 0.0])
        yt = np.cross(zt, xt)
        R = np.column_stack([xt, yt, zt])
        half = math.radians(min(max(jaw_deg, 0.0), 80.0)) / 2
        hinge_back = self.JAW_LENGTH * math.cos(half)
        hinge = tip - zt * hinge_back
        # The clevis mesh runs from the hinge back 2 mm into the shaft (no coplanar caps).
        shaft_end = hinge - zt * self.CLEVIS_LENGTH  # distal end of the shaft mesh (its origin)
        q = _quat_from_matrix(R).tolist()
        pb.resetBasePositionAndOrientation(shaft_body, shaft_end.tolist(), q, physicsClientId=cid)
        pb.resetBasePositionAndOrientation(clevis_body, hinge.tolist(), q, physicsClientId=cid)
        for sgn, body in zip((1.0, -1.0), (jaw_a, jaw_b)):
            ca, sa = math.cos(sgn * half), math.sin(sgn * half)
            Rj = R @ np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])  # rotate about tool x
            centre = hinge + Rj[:, 2] * self.JAW_LENGTH / 2
            pb.resetBasePositionAndOrientation(body, centre.tolist(), _quat_from_matrix(Rj).tolist(),
                                               physicsClientId=cid)
        return axis

    # ------------------------------------------------------------------ kinematics
    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), quaternion xyzw (4,)) of a URDF link frame in the world.

        Reads pybullet's inertial frame (st[0], st[1]): our URDF puts every inertial
        frame at its link origin, and these come back in double precision whereas the
        link-frame fields (st[4], st[5]) are rounded to float (~5e-8 m).
        """
        st = pb.getLinkState(self.robot, self.link_index[name], computeForwardKinematics=True,
                             physicsClientId=self._cid)
        return np.array(st[0]), np.array(st[1])

    def camera_pose_matrix(self) -> np.ndarray:
        """4x4 T_world_camera_optical."""
        p, q = self.link_pose(self.cfg.camera_frame)
        T = np.eye(4)
        T[:3, :3] = _matrix_from_quat(q)
        T[:3, 3] = p
        return T

    # ------------------------------------------------------------------ rendering
    def _render_raw(self, camera: CameraModel, flags: int) -> tuple[np.ndarray, np.ndarray, Any]:
        T = self.camera_pose_matrix()
        fwd = T[:3, 2]
        _, _, rgba, depth, seg = pb.getCameraImage(
            camera.width, camera.height, render_camera.view_matrix(T), render_camera.projection_matrix(camera),
            lightDirection=(-fwd).tolist(), lightColor=[1.0, 0.97, 0.93], lightDistance=1.0, shadow=0,
            lightAmbientCoeff=0.45, lightDiffuseCoeff=0.62, lightSpecularCoeff=0.18,
            renderer=pb.ER_TINY_RENDERER, flags=flags, physicsClientId=self._cid)
        rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (camera.height, camera.width, 4))[:, :, :3]
        depth_m = render_camera.depth_from_buffer(camera, np.reshape(np.asarray(depth, dtype=np.float32), (camera.height, camera.width)))
        return rgb, depth_m, seg

    def _light(self, rgb: np.ndarray, depth_m: np.ndarray, camera: CameraModel) -> np.ndarray:
        """Endoscope light: brighter near the lens (inverse-distance-ish) and vignetting."""
        if not self.cfg.light_falloff:
            return np.ascontiguousarray(rgb)
        gain = np.clip((0.08 / np.maximum(depth_m, 1e-3)) ** 0.9, 0.45, 1.3).astype(np.float32)
        v, u = np.ogrid[:camera.height, :camera.width]
        r2 = ((u - camera.cx) / camera.cx) ** 2 + ((v - camera.cy) / camera.cx) ** 2
        gain *= (1.0 - 0.28 * r2).astype(np.float32)
        out = rgb.astype(np.float32) * gain[..., None]
        return np.clip(out, 0, 255).astype(np.uint8)

    def render(self, camera: CameraModel | None = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 from camera_optical (``camera`` overrides the resolution)."""
        cam = camera or self.camera
        rgb, depth_m, _ = self._render_raw(cam, pb.ER_NO_SEGMENTATION_MASK)
        return self._light(rgb, depth_m, cam)

    def render_with_labels(self, camera: CameraModel | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb, depth along the optical axis in m (H, W) float32, instrument mask (H, W) bool)."""
        cam = camera or self.camera
        rgb, depth_m, seg = self._render_raw(cam, 0)
        seg = np.reshape(np.asarray(seg), (cam.height, cam.width))
        mask = np.isin(seg & ((1 << 24) - 1), np.array(self.instrument_bodies))
        return self._light(rgb, depth_m, cam), depth_m.astype(np.float32), mask

    # ------------------------------------------------------------------ truth
    def _tip_view(self, c: np.ndarray, R: np.ndarray, tip: np.ndarray, present: bool
                  ) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        p_cam = R.T @ (tip - c)
        uv = self.camera.project(p_cam)
        occluded = self._tissue_between(c, tip)
        in_view = bool(present and p_cam[2] > self.camera.near_clip and self.camera.in_image(uv) and not occluded)
        return p_cam, uv, occluded, in_view

    def working_distance(self, max_range: float = 0.5) -> float:
        """Distance (m) along the optical axis from the lens to the tissue surface (image centre).

        Ray-marched in 2 mm steps against the analytic relief, then bisected to 0.01 mm;
        NaN when the axis does not reach the tissue within ``max_range``.
        """
        T = self.camera_pose_matrix()
        c, f = T[:3, 3], T[:3, 2]
        s = np.arange(0.0, max_range + 1e-9, 0.002)
        pts = c[None] + s[:, None] * f[None]
        below = pts[:, 2] < self.tissue.height(pts[:, 0], pts[:, 1])
        if not below.any():
            return math.nan
        k = int(np.argmax(below))
        if k == 0:
            return 0.0
        lo, hi = float(s[k - 1]), float(s[k])
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            p = c + mid * f
            if p[2] < self.tissue.height(p[0], p[1]):
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)

    def truth(self) -> Truth:
        c, quat = self.link_pose(self.cfg.camera_frame)
        R = _matrix_from_quat(quat)
        p_cam, uv, occluded, in_view = self._tip_view(c, R, self._tip, self._tool_present)
        extra: dict[str, Any] = {"tool_present": self._tool_present}
        if self.second_bodies:
            _, uv2, _, in2 = self._tip_view(c, R, self._tip2, self._second_present)
            extra.update(second_tip_world=self._tip2.copy(), second_tip_uv=uv2, second_tip_in_view=in2,
                         second_present=self._second_present)
        p_i, _ = self.link_pose(self.cfg.scope_base_frame)
        p_t, _ = self.link_pose(self.cfg.scope_tip_frame)
        d = p_t - p_i
        lam = float((self.trocar - p_i) @ d / (d @ d))
        rcm = p_i + lam * d
        return Truth(
            t=self._t, q=self.q, tool_tip_world=self._tip.copy(), tip_uv=uv, tip_in_view=in_view,
            tip_depth=float(p_cam[2]), tip_occluded=occluded, tool_axis_world=self._tool_axis.copy(),
            rcm_point=rcm, trocar=self.trocar.copy(), rcm_error_mm=float(np.linalg.norm(self.trocar - rcm) * 1e3),
            lambda_ratio=lam, camera_pose=(c.copy(), quat),
            camera_tissue_clearance=float(c[2] - self.tissue.height(c[0], c[1])),
            phase=self.scenario.phase(self._t), **extra)

    def _tissue_between(self, a: np.ndarray, b: np.ndarray, n: int = 48, skip: float = 0.002) -> bool:
        """Does the tissue surface cross the segment a -> b (ignoring the last ``skip`` m at b)?"""
        L = float(np.linalg.norm(b - a))
        if L <= skip:
            return False
        s = np.linspace(0.0, 1.0 - skip / L, n)
        pts = a[None] + s[:, None] * (b - a)[None]
        return bool(np.any(pts[:, 2] < self.tissue.height(pts[:, 0], pts[:, 1])))

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        if not getattr(self, "_closed", True):
            self._closed = True
            try:
                pb.disconnect(physicsClientId=self._cid)
            except pb.error:
                pass

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


# =========================================================================== bench / CLI
def bench(n_render: int = 20, n_step: int = 2000, cfg: WorldConfig | None = None) -> dict[str, float]:
    """Timings on this machine: build, render fps at 640x480 and 320x240, step and truth cost."""
    t0 = time.perf_counter()
    w = SimWorld(cfg or WorldConfig())
    out = {"build_s": time.perf_counter() - t0}
    try:
        for (wd, ht) in ((640, 480), (320, 240)):
            cam = w.camera.scaled(wd, ht)
            w.render(cam)
            t0 = time.perf_counter()
            for _ in range(n_render):
                w.step(1 / 30, np.zeros(7))
                w.render(cam)
            out[f"render_fps_{wd}x{ht}"] = n_render / (time.perf_counter() - t0)
        qd = np.full(7, 0.01)
        t0 = time.perf_counter()
        for i in range(n_step):
            w.step(0.002, qd if i % 2 else -qd)
        out["step_us"] = (time.perf_counter() - t0) / n_step * 1e6
        t0 = time.perf_counter()
        for _ in range(200):
            w.truth()
        out["truth_us"] = (time.perf_counter() - t0) / 200 * 1e6
    finally:
        w.close()
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="lapcam pybullet world")
    ap.add_argument("--bench", action="store_true", help="print render/step timings")
    ap.add_argument("--snapshot", metavar="PNG", help="write the view at --time to a PNG")
    ap.add_argument("--time", type=float, default=0.0)
    ap.add_argument("--scenario", default="sweep")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--view-angle", type=float, default=0.0)
    a = ap.parse_args(argv)
    cfg = WorldConfig.from_yaml(scenario=a.scenario, seed=a.seed, **({"view_angle_deg": a.view_angle} if a.view_angle else {}))
    if a.bench:
        for k, v in bench(cfg=cfg).items():
            print(f"{k:>22s}: {v:9.2f}")
    if a.snapshot:
        import cv2

        with SimWorld(cfg) as w:
            w.step(a.time)
            img = w.render()
            tr = w.truth()
            cv2.imwrite(a.snapshot, img[:, :, ::-1])
            print(f"t={tr.t:.2f} tip_uv={tr.tip_uv.round(1)} in_view={tr.tip_in_view} depth={tr.tip_depth:.4f} "
                  f"rcm_err={tr.rcm_error_mm:.3f} mm lambda={tr.lambda_ratio:.4f} phase={tr.phase}")


if __name__ == "__main__":
    main()
