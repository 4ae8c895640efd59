"""Pinhole model of the scope camera, shared by the renderer and everyone who projects.

Why one class: the simulator renders with exactly the matrices built here, so a world
point lands on the pixel that ``project`` predicts, and the controller/tracker can use
``K`` from the same parameters (config/camera.yaml) without calibration.

Conventions
-----------
* ``camera_optical`` frame: z forward (out of the lens), x right, y down.
* Pixel coordinates (docs/CONTRACTS.md): ``u = fx x/z + cx``, ``v = fy y/z + cy`` with
  ``cx = w/2``, ``cy = h/2``, and a point projecting to (u, v) is drawn in the numpy
  image at column u, row v (the centroid of a rendered blob's pixel indices equals
  ``project`` of its centre; no +0.5). The projection matrix carries the small
  offsets that make pybullet's TinyRenderer honour this.
* OpenGL (pybullet) camera: looks down -z, y up. ``T_cam_gl = diag(1, -1, -1)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

# Rotation from the OpenGL camera frame to the optical frame (and back: it is its own inverse).
_R_OPT_GL = np.diag([1.0, -1.0, -1.0])


@dataclass
class CameraModel:
    """Ideal pinhole camera (no distortion), square pixels, centred principal point."""

    width: int = 640
    height: int = 480
    vertical_fov_deg: float = 60.0
    near: float = 0.002
    far: float = 0.6

    # ------------------------------------------------------------------ intrinsics
    @property
    def fy(self) -> float:
        return (self.height / 2.0) / math.tan(math.radians(self.vertical_fov_deg) / 2.0)

    @property
    def fx(self) -> float:
        return self.fy  # square pixels

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def horizontal_fov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.width / 2.0) / self.fx))

    # ------------------------------------------------------------------ projection
    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Project points given in camera_optical to pixels.

        (3,) -> (2,); (N, 3) -> (N, 2). Points with z <= 0 give inf/nan-free but
        meaningless values (caller checks ``z > 0``; see ``in_front``).
        """
        p = np.asarray(p_cam, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p)
        z = p[:, 2]
        z_safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
        uv = np.stack([self.fx * p[:, 0] / z_safe + self.cx, self.fy * p[:, 1] / z_safe + self.cy], axis=1)
        return uv[0] if single else uv

    def unproject(self, uv: np.ndarray, depth: float | np.ndarray = 1.0) -> np.ndarray:
        """Pixel(s) and depth along the optical axis -> point(s) in camera_optical."""
        uv = np.asarray(uv, dtype=float)
        single = uv.ndim == 1
        uv = np.atleast_2d(uv)
        d = np.broadcast_to(np.asarray(depth, dtype=float), (uv.shape[0],))
        x = (uv[:, 0] - self.cx) / self.fx * d
        y = (uv[:, 1] - self.cy) / self.fy * d
        p = np.stack([x, y, d], axis=1)
        return p[0] if single else p

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> bool | np.ndarray:
        """True where the pixel centre lies on the image (pixel indices -0.5 .. w-0.5)."""
        uv = np.asarray(uv, dtype=float)
        u, v = uv[..., 0], uv[..., 1]
        return ((u >= -0.5 + margin) & (u < self.width - 0.5 - margin)
                & (v >= -0.5 + margin) & (v < self.height - 0.5 - margin))

    # ------------------------------------------------------------------ pybullet matrices
    def view_matrix(self, T_world_cam: np.ndarray) -> list[float]:
        """pybullet view matrix (16 floats, column-major) for a camera_optical pose."""
        T = np.asarray(T_world_cam, dtype=float)
        T_world_gl = np.eye(4)
        T_world_gl[:3, :3] = T[:3, :3] @ _R_OPT_GL
        T_world_gl[:3, 3] = T[:3, 3]
        view = np.linalg.inv(T_world_gl)
        return view.flatten(order="F").tolist()

    def projection_matrix(self) -> list[float]:
        """pybullet/OpenGL projection matrix (16 floats, column-major).

        For a point (x, y, z) in camera_optical, x_gl = x, y_gl = -y, z_gl = -z, so
        x_ndc = P00 x/z - P02 and y_ndc = -P11 y/z - P12. pybullet's TinyRenderer
        (measured, see tests/test_sim_world.py) puts NDC x at column (x_ndc + 1) w/2 and
        NDC y at row (1 - y_ndc) h/2 - 1 (its vertical flip is off by one row). Requiring
        column = fx x/z + cx and row = fy y/z + cy gives P00 = 2 fx/w, P02 = 1 - 2 cx/w
        (0 for cx = w/2), P11 = 2 fy/h, P12 = 2 (cy + 1)/h - 1 (2/h for cy = h/2).
        """
        w, h, n, f = float(self.width), float(self.height), float(self.near), float(self.far)
        P = np.zeros((4, 4))
        P[0, 0] = 2.0 * self.fx / w
        P[0, 2] = 1.0 - 2.0 * self.cx / w            # 0 for cx = w/2
        P[1, 1] = 2.0 * self.fy / h
        P[1, 2] = 2.0 * (self.cy + 1.0) / h - 1.0    # 2/h for cy = h/2 (TinyRenderer row offset)
        P[2, 2] = -(f + n) / (f - n)
        P[2, 3] = -2.0 * f * n / (f - n)
        P[3, 2] = -1.0
        return P.flatten(order="F").tolist()

    def depth_from_buffer(self, zbuf: np.ndarray) -> np.ndarray:
        """pybullet depth buffer (0..1) -> metric depth along the optical axis (m)."""
        n, f = self.near, self.far
        zb = np.asarray(zbuf, dtype=float)
        return f * n / (f - (f - n) * zb)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "CameraModel":
        """Build from the ros__parameters of config/camera.yaml (or a plain dict).

        Accepts ``near_clip``/``far_clip`` (YAML names) or ``near``/``far``.
        """
        d = dict(params)
        if "/**" in d:  # a whole ROS-params file was passed
            d = dict(d["/**"].get("ros__parameters", {}))
        elif "ros__parameters" in d:
            d = dict(d["ros__parameters"])
        kw: dict[str, Any] = {}
        if "width" in d:
            kw["width"] = int(d["width"])
        if "height" in d:
            kw["height"] = int(d["height"])
        if "vertical_fov_deg" in d:
            kw["vertical_fov_deg"] = float(d["vertical_fov_deg"])
        if "near_clip" in d or "near" in d:
            kw["near"] = float(d.get("near_clip", d.get("near")))
        if "far_clip" in d or "far" in d:
            kw["far"] = float(d.get("far_clip", d.get("far")))
        return cls(**kw)

    def scaled(self, width: int, height: int) -> "CameraModel":
        """Same field of view at another resolution (e.g. 320x240 for speed)."""
        return CameraModel(width, height, self.vertical_fov_deg, self.near, self.far)
