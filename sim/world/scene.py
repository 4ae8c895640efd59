"""The static scene as pybullet bodies: tissue, background, abdominal wall with its cannulas.

Why every asset is cached on disk under a key of its parameters (and of the generating
code for the tissue): pybullet loads meshes and textures from files, and the 2048-texel
tissue texture takes seconds to build, so each tissue seed is built once per machine.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pybullet as pb

from sim import textures
from sim.scenario import TWO_INSTRUMENT_SCENARIOS
from sim.world.config import WorldConfig
from sim.world.meshes import cached_obj, frame_obj, tube_obj, wall_obj
from sim.world.tissue import TissueSurface, add_tissue_grain

# Colours (RGB 0..1; rendered values vary with shading, roughly x0.5..1.05).
CANNULA_RGBA = (0.55, 0.60, 0.70, 1.0)
WALL_RGB = (0.80, 0.55, 0.50)
BACKGROUND_RGB = (0.70, 0.30, 0.28)


def code_hash() -> str:
    """Hash of the code that generates cached assets: editing it invalidates the cache."""
    src = inspect.getsource(textures) + inspect.getsource(TissueSurface)
    return textures.cache_key(src=src)


def body(cid: int, vs: int, pos: Sequence[float] = (0, 0, 0), orn: Sequence[float] = (0, 0, 0, 1)) -> int:
    """A massless, collision-free body showing visual shape ``vs`` (the sim never simulates contact)."""
    return pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vs,
                              basePosition=list(pos), baseOrientation=list(orn), physicsClientId=cid)


def mesh_body(cid: int, path: Path, rgba: Sequence[float], texture: Path | None = None,
              pos: Sequence[float] = (0, 0, 0), orn: Sequence[float] = (0, 0, 0, 1)) -> int:
    """A body showing an OBJ mesh; pybullet binds a texture to a body only once it exists."""
    vs = pb.createVisualShape(pb.GEOM_MESH, fileName=str(path), rgbaColor=list(rgba),
                              specularColor=[0.25, 0.22, 0.22], physicsClientId=cid)
    if vs < 0:
        raise RuntimeError(f"could not load mesh {path}")
    b = body(cid, vs, pos, orn)
    if texture is not None:
        tex = pb.loadTexture(str(texture), physicsClientId=cid)
        pb.changeVisualShape(b, -1, textureUniqueId=tex, rgbaColor=list(rgba), physicsClientId=cid)
    return b


def tissue_texture(ts: TissueSurface, cfg: WorldConfig, tkey: str) -> Path:
    """The tissue texture PNG; with fine grain its key also covers the grain's own code and amount."""
    if cfg.tissue_detail > 0.0:
        return textures.cached_png(
            "tissue_tex", textures.cache_key(k=tkey, n=cfg.texture_size, detail=round(cfg.tissue_detail, 4),
                                             dcode=textures.cache_key(src=inspect.getsource(add_tissue_grain))),
            lambda: add_tissue_grain(ts.texture_rgb(cfg.texture_size, cfg.tissue_seed), cfg.tissue_seed,
                                     2.0 * ts.half, cfg.tissue_detail))
    return textures.cached_png("tissue_tex", textures.cache_key(k=tkey, n=cfg.texture_size),
                               lambda: ts.texture_rgb(cfg.texture_size, cfg.tissue_seed))


@dataclass(frozen=True)
class SceneBodies:
    """pybullet body ids of the static scene (nothing moves them after the build)."""

    tissue: int
    background: int
    wall: int
    trocar: int
    port: int


def build_scene(cid: int, cfg: WorldConfig, ts: TissueSurface, trocar: np.ndarray, port: np.ndarray,
                port2: np.ndarray) -> SceneBodies:
    """Load every static body; the wall gets a hole for the second port only if that instrument is built."""
    tkey = textures.cache_key(kind="tissue", c=[round(ts.cx, 6), round(ts.cy, 6)], z=ts.z0, h=ts.half,
                              seed=cfg.tissue_seed, code=code_hash())
    tex = tissue_texture(ts, cfg, tkey)
    mesh = cached_obj("tissue", textures.cache_key(k=tkey, n=cfg.tissue_grid), lambda: ts.obj_text(cfg.tissue_grid))
    tissue_body = mesh_body(cid, mesh, (1, 1, 1, 1), tex)

    x0, x1, y0, y1 = ts.bounds()
    bg = cached_obj("background", textures.cache_key(b=[round(v, 6) for v in (x0, x1, y0, y1)], z=ts.z0),
                    lambda: frame_obj(x0, x1, y0, y1, 0.4, ts.z0))
    bg_tex = textures.cached_png("background_tex", textures.cache_key(c=BACKGROUND_RGB),
                                 lambda: textures.plain_texture(256, BACKGROUND_RGB, 1, 0.2))
    background_body = mesh_body(cid, bg, (1, 1, 1, 1), bg_tex)

    holes = [(float(trocar[0]), float(trocar[1])), (float(port[0]), float(port[1]))]
    if cfg.second_instrument or cfg.scenario in TWO_INSTRUMENT_SCENARIOS:
        holes.append((float(port2[0]), float(port2[1])))
    wc = 0.5 * (trocar[:2] + port[:2])
    wall = cached_obj("wall", textures.cache_key(c=list(wc.round(6)), z=float(trocar[2]), t=cfg.wall_thickness,
                                                 holes=[list(np.round(h, 6)) for h in holes]),
                      lambda: wall_obj(float(wc[0]), float(wc[1]), 0.3, float(trocar[2]), cfg.wall_thickness,
                                       holes, 0.009))
    wall_body = mesh_body(cid, wall, (*WALL_RGB, 1.0))
    tube = cached_obj("cannula", textures.cache_key(r=0.0065, L=cfg.wall_thickness + 0.01),
                      lambda: tube_obj(0.0065, cfg.wall_thickness + 0.01))
    trocar_body = mesh_body(cid, tube, CANNULA_RGBA, pos=trocar)
    port_body = mesh_body(cid, tube, CANNULA_RGBA, pos=port)
    return SceneBodies(tissue_body, background_body, wall_body, trocar_body, port_body)
