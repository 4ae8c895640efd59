"""pybullet matrices for the product's camera model, so the simulator renders with its exact K.

Conventions: the optical frame of lapcam_nodes.core.camera (z forward, y down); the OpenGL
(pybullet) camera looks down -z with y up, ``T_cam_gl = diag(1, -1, -1)``.
"""
from __future__ import annotations

import numpy as np

from lapcam_nodes.core.camera import CameraModel

# Rotation from the OpenGL camera frame to the optical frame (and back: it is its own inverse).
_R_OPT_GL = np.diag([1.0, -1.0, -1.0])


def view_matrix(T_world_cam: np.ndarray) -> list[float]:
    """pybullet view matrix (16 floats, column-major) for a camera_optical pose."""
    T = np.asarray(T_world_cam, dtype=float)
    T_world_gl = np.eye(4)
    T_world_gl[:3, :3] = T[:3, :3] @ _R_OPT_GL
    T_world_gl[:3, 3] = T[:3, 3]
    return np.linalg.inv(T_world_gl).flatten(order="F").tolist()


def projection_matrix(cam: CameraModel) -> list[float]:
    """pybullet/OpenGL projection matrix (16 floats, column-major) that honours K.

    For a point (x, y, z) in camera_optical, x_gl = x, y_gl = -y, z_gl = -z, so
    x_ndc = P00 x/z - P02 and y_ndc = -P11 y/z - P12. pybullet's TinyRenderer
    (measured, see tests/test_sim_world.py) puts NDC x at column (x_ndc + 1) w/2 and
    NDC y at row (1 - y_ndc) h/2 - 1 (its vertical flip is off by one row). Requiring
    column = fx x/z + cx and row = fy y/z + cy gives P00 = 2 fx/w, P02 = 1 - 2 cx/w,
    P11 = 2 fy/h, P12 = 2 (cy + 1)/h - 1.
    """
    w, h, n, f = float(cam.width), float(cam.height), float(cam.near_clip), float(cam.far_clip)
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * cam.fx / w
    P[0, 2] = 1.0 - 2.0 * cam.cx / w            # 0 for cx = w/2
    P[1, 1] = 2.0 * cam.fy / h
    P[1, 2] = 2.0 * (cam.cy + 1.0) / h - 1.0    # 2/h for cy = h/2 (TinyRenderer row offset)
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2.0 * f * n / (f - n)
    P[3, 2] = -1.0
    return P.flatten(order="F").tolist()


def depth_from_buffer(cam: CameraModel, zbuf: np.ndarray) -> np.ndarray:
    """pybullet depth buffer (0..1) -> metric depth along the optical axis (m)."""
    n, f = cam.near_clip, cam.far_clip
    return f * n / (f - (f - n) * np.asarray(zbuf, dtype=float))
