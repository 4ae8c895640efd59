"""Laparoscopic instruments: a shaft through a fixed port, a clevis and two jaws, posed from a tip path.

Why posed, not simulated: an instrument only has to be seen, so each step its bodies are
placed so that the jaw tips meet at the path's tip and the shaft runs through the port
(the pivot a real instrument has in the abdominal wall).

A tool path is any object with ``tip_position(t) -> (3,)`` and ``phase(t) -> str``;
optionally ``jaw_opening_deg(t)`` (default 30 degrees) and ``present(t)`` (False: the
instrument is out of the abdomen and not drawn).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import pybullet as pb

from sim import textures
from sim.world.meshes import cached_obj, capped_tube_obj
from sim.world.rotations import quat_from_matrix
from sim.world.scene import body, code_hash

# Geometry (m).
SHAFT_RADIUS = 0.005
SHAFT_LENGTH = 0.36
CLEVIS_LENGTH = 0.006
CLEVIS_RADIUS = 0.0042
JAW_LENGTH = 0.009
JAW_OPENING_DEG = 30.0

# Colours (RGB 0..1; rendered values vary with shading, roughly x0.5..1.05).
SHAFT_RGBA = (0.07, 0.07, 0.08, 1.0)
JAW_RGBA = (0.66, 0.67, 0.70, 1.0)

Bodies = tuple[int, int, int, int]   # shaft, clevis, jaw, jaw


class StaticPath:
    """A tool that stays where it is (default path of the second instrument)."""

    def __init__(self, p: np.ndarray) -> None:
        self.p = np.asarray(p, float)

    def tip_position(self, t: float) -> np.ndarray:
        return self.p.copy()

    def phase(self, t: float) -> str:
        return "dwell"


def path_present(path: Any, t: float) -> bool:
    """``present`` is optional in the protocol: scenario paths are always in the abdomen."""
    f = getattr(path, "present", None)
    return True if f is None else bool(f(t))


def path_jaw(path: Any, t: float) -> float:
    """``jaw_opening_deg`` is optional in the protocol: scenario paths get JAW_OPENING_DEG."""
    f = getattr(path, "jaw_opening_deg", None)
    return JAW_OPENING_DEG if f is None else float(f(t))


def visual_shapes(cid: int) -> tuple[int, int, int]:
    """(shaft, clevis, jaw) visual shapes, shared by every instrument of the world."""
    shaft = cached_obj("shaft", textures.cache_key(r=SHAFT_RADIUS, L=SHAFT_LENGTH, code=code_hash()),
                       lambda: capped_tube_obj(SHAFT_RADIUS, SHAFT_LENGTH))
    clevis = cached_obj("clevis", textures.cache_key(r=CLEVIS_RADIUS, L=CLEVIS_LENGTH, code=code_hash()),
                        lambda: capped_tube_obj(CLEVIS_RADIUS, CLEVIS_LENGTH + 0.002, 0.002))
    shaft_vs = pb.createVisualShape(pb.GEOM_MESH, fileName=str(shaft), rgbaColor=list(SHAFT_RGBA),
                                    specularColor=[0.3, 0.3, 0.3], physicsClientId=cid)
    clevis_vs = pb.createVisualShape(pb.GEOM_MESH, fileName=str(clevis), rgbaColor=list(JAW_RGBA),
                                     specularColor=[0.8, 0.8, 0.8], physicsClientId=cid)
    jaw_vs = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.0014, 0.0011, JAW_LENGTH / 2],
                                  rgbaColor=list(JAW_RGBA), specularColor=[0.8, 0.8, 0.8], physicsClientId=cid)
    return shaft_vs, clevis_vs, jaw_vs


def instrument_bodies(cid: int, vs: tuple[int, int, int]) -> Bodies:
    """One instrument's bodies (shaft, clevis, jaw, jaw), created in this order so body ids stay stable."""
    shaft_vs, clevis_vs, jaw_vs = vs
    return body(cid, shaft_vs), body(cid, clevis_vs), body(cid, jaw_vs), body(cid, jaw_vs)


def pose_instrument(cid: int, bodies: Sequence[int], tip: np.ndarray, port: np.ndarray, jaw_deg: float,
                    present: bool) -> np.ndarray:
    """Place shaft, clevis and jaws so that the jaw tips meet at ``tip``; returns the tool axis."""
    shaft_body, clevis_body, jaw_a, jaw_b = bodies
    axis = port - tip                             # from the tip toward the port
    axis = axis / np.linalg.norm(axis)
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
    hinge_back = JAW_LENGTH * math.cos(half)
    hinge = tip - zt * hinge_back
    # The clevis mesh runs from the hinge back 2 mm into the shaft (no coplanar caps).
    shaft_end = hinge - zt * CLEVIS_LENGTH  # distal end of the shaft mesh (its origin)
    q = quat_from_matrix(R).tolist()
    pb.resetBasePositionAndOrientation(shaft_body, shaft_end.tolist(), q, physicsClientId=cid)
    pb.resetBasePositionAndOrientation(clevis_body, hinge.tolist(), q, physicsClientId=cid)
    for sgn, b in zip((1.0, -1.0), (jaw_a, jaw_b)):
        ca, sa = math.cos(sgn * half), math.sin(sgn * half)
        Rj = R @ np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])  # rotate about tool x
        centre = hinge + Rj[:, 2] * JAW_LENGTH / 2
        pb.resetBasePositionAndOrientation(b, centre.tolist(), quat_from_matrix(Rj).tolist(), physicsClientId=cid)
    return axis
