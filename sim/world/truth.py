"""Ground truth of the world at one instant: where the tips are, whether the camera sees them.

Why from the link poses and the analytic tissue, not from a rendered image: it needs no
render, so it is the same at every resolution and can be asked for at any tick (the expert
decides at 10 Hz, frames come at 15 Hz, the sim node publishes it with every joint state).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lapcam_nodes.core.camera import CameraModel
from sim.world.tissue import TissueSurface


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


def tissue_between(tissue: TissueSurface, a: np.ndarray, b: np.ndarray, n: int = 48, skip: float = 0.002) -> bool:
    """Does the tissue surface cross the segment a -> b (ignoring the last ``skip`` m at b)?"""
    L = float(np.linalg.norm(b - a))
    if L <= skip:
        return False
    s = np.linspace(0.0, 1.0 - skip / L, n)
    pts = a[None] + s[:, None] * (b - a)[None]
    return bool(np.any(pts[:, 2] < tissue.height(pts[:, 0], pts[:, 1])))


def tip_view(camera: CameraModel, tissue: TissueSurface, c: np.ndarray, R: np.ndarray, tip: np.ndarray,
             present: bool) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """(tip in camera coordinates, its pixel, occluded by tissue, in view) for a camera at ``c``, ``R``."""
    p_cam = R.T @ (tip - c)
    uv = camera.project(p_cam)
    occluded = tissue_between(tissue, c, tip)
    in_view = bool(present and p_cam[2] > camera.near_clip and camera.in_image(uv) and not occluded)
    return p_cam, uv, occluded, in_view


def working_distance(T: np.ndarray, tissue: TissueSurface, max_range: float = 0.5) -> float:
    """Distance (m) along the optical axis of camera pose ``T`` to the tissue surface (image centre).

    Ray-marched in 2 mm steps against the analytic relief, then bisected to 0.01 mm;
    NaN when the axis does not reach the tissue within ``max_range``.
    """
    c, f = T[:3, 3], T[:3, 2]
    s = np.arange(0.0, max_range + 1e-9, 0.002)
    pts = c[None] + s[:, None] * f[None]
    below = pts[:, 2] < tissue.height(pts[:, 0], pts[:, 1])
    if not below.any():
        return math.nan
    k = int(np.argmax(below))
    if k == 0:
        return 0.0
    lo, hi = float(s[k - 1]), float(s[k])
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        p = c + mid * f
        if p[2] < tissue.height(p[0], p[1]):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
