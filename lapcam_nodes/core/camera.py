"""Pinhole model of the scope camera: the one K that the controller, the tracker and the renderer use.

A calibrated scope is described by its ``sensor_msgs/CameraInfo`` (``from_camera_info``:
focal lengths and principal point, which need not be the image centre); without a
calibration the model is built from a vertical field of view with a centred principal
point (config/camera.yaml). The simulator renders with exactly this K (sim/render_camera.py),
so a world point lands on the pixel that ``project`` predicts.

Conventions (docs/CONTRACTS.md): ``camera_optical`` frame, z forward, x right, y down;
``u = fx x/z + cx``, ``v = fy y/z + cy``; a point projecting to (u, v) is drawn in the
numpy image at column u, row v (no +0.5).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """Ideal pinhole camera (no distortion). fx, fy, cx, cy left at 0 are derived: square
    pixels from ``vertical_fov_deg`` and a principal point at the image centre."""

    width: int = 640
    height: int = 480
    vertical_fov_deg: float = 60.0
    near_clip: float = 0.002          # m, renderer only
    far_clip: float = 0.6             # m, renderer only
    fx: float = 0.0                   # px; 0 = from vertical_fov_deg
    fy: float = 0.0
    cx: float = 0.0                   # px; 0 = width / 2
    cy: float = 0.0
    frame_id: str = field(default="camera_optical")

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size {self.width}x{self.height} is not positive")
        if self.fy:     # a given focal length wins; the field of view follows it
            object.__setattr__(self, "vertical_fov_deg",
                               math.degrees(2.0 * math.atan((self.height / 2.0) / self.fy)))
        fy = self.fy or (self.height / 2.0) / math.tan(math.radians(self.vertical_fov_deg) / 2.0)
        object.__setattr__(self, "fy", float(fy))
        object.__setattr__(self, "fx", float(self.fx or fy))
        object.__setattr__(self, "cx", float(self.cx or self.width / 2.0))
        object.__setattr__(self, "cy", float(self.cy or self.height / 2.0))
        if not all(math.isfinite(x) and x > 0 for x in (self.fx, self.fy, self.cx, self.cy)):
            raise ValueError(f"camera intrinsics not finite and positive: {self.K.tolist()}")

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def principal_point(self) -> np.ndarray:
        """Where the optical axis meets the image: the point the controller centres on."""
        return np.array([self.cx, self.cy])

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_camera_info(cls, k: Sequence[float], width: int, height: int, **kw: Any) -> "CameraModel":
        """From ``CameraInfo.k`` (row-major 3x3), width and height; a K without focal lengths
        (an uncalibrated driver's zeros) is refused, not guessed."""
        K = np.asarray(k, dtype=float).reshape(3, 3)
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError(f"CameraInfo.k has no focal lengths: {K.ravel().tolist()}")
        return cls(int(width), int(height), fx=float(K[0, 0]), fy=float(K[1, 1]),
                   cx=float(K[0, 2]), cy=float(K[1, 2]), **kw)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "CameraModel":
        """From the ros__parameters of config/camera.yaml (a flat dict or a whole file)."""
        from lapcam_nodes.core.params import from_flat

        d = dict(params)
        if "/**" in d:
            d = dict(d["/**"].get("ros__parameters", {}))
        elif "ros__parameters" in d:
            d = dict(d["ros__parameters"])
        return from_flat(cls, d, strict=False)

    def scaled(self, width: int, height: int) -> "CameraModel":
        """The same optics at another resolution (e.g. 320x240 for speed): the vertical field of
        view and the pixel aspect are kept, the principal point keeps its place in the picture
        (at another aspect ratio the view is cropped or widened at the sides, not stretched)."""
        sx, sy = width / self.width, height / self.height
        return replace(self, width=int(width), height=int(height), fx=self.fx * sy, fy=self.fy * sy,
                       cx=self.cx * sx, cy=self.cy * sy)

    # ------------------------------------------------------------------ projection
    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Points in camera_optical -> pixels. (3,) -> (2,); (N, 3) -> (N, 2). Points with
        z <= 0 give finite but meaningless values (the caller checks z > 0)."""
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
        p = np.stack([(uv[:, 0] - self.cx) / self.fx * d, (uv[:, 1] - self.cy) / self.fy * d, d], axis=1)
        return p[0] if single else p

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> bool | np.ndarray:
        """True where the pixel centre lies on the image (pixel indices -0.5 .. w-0.5)."""
        uv = np.asarray(uv, dtype=float)
        u, v = uv[..., 0], uv[..., 1]
        return ((u >= -0.5 + margin) & (u < self.width - 0.5 - margin)
                & (v >= -0.5 + margin) & (v < self.height - 0.5 - margin))
