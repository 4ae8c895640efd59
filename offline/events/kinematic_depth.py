"""Working distance from images *and* the arm's joint states (kinematic context).

Two tools:

1. ``camera_axial_travel`` + ``fused_log_depth`` (used by default, depth.depth_signal):
   the camera's travel s(t) along its own optical axis from forward kinematics, and
   z(t) = Z0 - s(t) with the start distance Z0 from the image cue's log-scale changes.
   Metric, and exact in smoke and while the scope is out for cleaning (flow fails there).
2. ``KinematicDepth`` (optional, ``SignalParams.kinematic_depth``, off): triangulation
   of the tissue at the image centre, described below.  On the simulator it was not
   better than the image cue (docs/events.md), so it is off by default.

Why triangulation: z(t) of the paper is the depth of the surgical region at the image centre.  The
flow-scale cue of signals.py only sees the camera moving along its axis; when the
view pans over a fold the centre depth changes with no magnification at all (on the
simulated procedures about a quarter of the true depth events are such).  With the
camera poses from the joint states (forward kinematics of the arm + scope URDF,
lapcam_nodes.core.kinematics) the tissue at the image centre can be triangulated:

- keyframe k: grey image, camera pose (R_k, p_k);
- when the camera has moved by a baseline >= ``kt_baseline_m`` from the keyframe, DIS
  flow from the keyframe to the current frame gives correspondences; grid points that
  land within ``kt_centre_px`` of the current image centre (textured, off the
  instruments) are triangulated (midpoint of the two viewing rays), and the median of
  their depth along the current optical axis is z(t) (metres, absolute); the current
  frame becomes the keyframe.  A keyframe older than ``max_key_age_s`` (0.5 s) is
  renewed without a measurement: over longer times the instruments' deformation of the
  tissue (a press close to the scope shifts much of the view by ~10 px) would read as
  parallax;
- between triangulations z is carried along by the camera's own axial motion
  (z -= delta p . z_axis): the tissue is static apart from the instruments' local
  deformation, so this is exact for pure advance / retreat and still views.

Without joint states or camera info the parser falls back to the image-only cue.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

__all__ = ["PoseSource", "triangulate_midpoint", "KinematicDepth"]


class PoseSource:
    """Camera pose (R, p) in the robot base frame from joint positions (Pinocchio)."""

    def __init__(self, urdf_path: str | Path | None, joint_names: Sequence[str]) -> None:
        from lapcam_nodes.core.kinematics import DEFAULT_URDF, ScopeKinematics

        self.kin = ScopeKinematics(urdf_path or DEFAULT_URDF, list(joint_names))

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.kin.update(np.asarray(q, float))
        return self.kin.R_cam.copy(), self.kin.p_cam.copy()


def triangulate_midpoint(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Midpoints of the closest points of rays o1 + s d1 and o2 + u d2 (d: N x 3).

    Returns (X: N x 3, sin of the angle between the rays: N, gap: N = distance between the
    rays' closest points, which is 0 for a static point seen from exact poses); parallel
    rays give NaN.
    """
    w0 = o1[None, :] - o2[None, :]
    a = np.einsum("ij,ij->i", d1, d1)
    b = np.einsum("ij,ij->i", d1, d2)
    c = np.einsum("ij,ij->i", d2, d2)
    d = d1 @ w0[0]
    e = d2 @ w0[0]
    den = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 1e-12, (b * e - c * d) / den, np.nan)
        u = np.where(den > 1e-12, (a * e - b * d) / den, np.nan)
    P1 = o1[None, :] + s[:, None] * d1
    P2 = o2[None, :] + u[:, None] * d2
    X = 0.5 * (P1 + P2)
    cross = np.linalg.norm(np.cross(d1, d2), axis=1)
    sin = cross / np.maximum(np.sqrt(a * c), 1e-12)
    return X, sin, np.linalg.norm(P1 - P2, axis=1)


@dataclass
class _Key:
    grey: np.ndarray
    R: np.ndarray
    p: np.ndarray
    ok: np.ndarray     # grid points usable in the keyframe (textured, in the field, off the tools)
    t: float = 0.0


class KinematicDepth:
    """Streaming z(t) at the image centre by triangulation against a keyframe."""

    def __init__(self, K_work: np.ndarray, grid_pts: np.ndarray, size: tuple[int, int],
                 baseline_m: float, centre_px: float, min_points: int, min_sin: float = 0.02,
                 max_key_age_s: float = 0.5, max_gap_px: float = 1.0,
                 preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST) -> None:
        self.K = np.asarray(K_work, float)
        self.Kinv = np.linalg.inv(self.K)
        self.pts = np.asarray(grid_pts, np.float32)
        self.W, self.H = size
        self.baseline = baseline_m
        self.centre_px = centre_px
        self.min_points = min_points
        self.min_sin = min_sin
        self.max_key_age = max_key_age_s
        self.max_gap_px = max_gap_px
        self._dis = cv2.DISOpticalFlow_create(preset)
        self._key: _Key | None = None
        self.debug = False
        self._z: float | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._ix = np.clip(self.pts[:, 0].astype(int), 0, self.W - 1)
        self._iy = np.clip(self.pts[:, 1].astype(int), 0, self.H - 1)

    def _rays(self, uv: np.ndarray, R: np.ndarray) -> np.ndarray:
        h = np.column_stack([uv, np.ones(len(uv))]) @ self.Kinv.T
        return h @ R.T

    def update(self, grey: np.ndarray, R: np.ndarray, p: np.ndarray, usable: np.ndarray,
               t: float = 0.0) -> tuple[float, bool]:
        """(z in m or NaN while unknown, measured-by-triangulation this frame)."""
        measured = False
        if self._z is not None and self._last is not None:
            # carry z along the camera's own motion along its axis
            self._z -= float((p - self._last[1]) @ R[:, 2])
        self._last = (R, p)
        if self._key is None:
            self._key = _Key(grey, R, p, usable, t)
            return (self._z if self._z is not None else float("nan")), False
        k = self._key
        if float(np.linalg.norm(p - k.p)) < self.baseline:
            if t - k.t > self.max_key_age:
                # an old keyframe sees the instruments' deformation of the tissue (a press
                # near the scope moves the whole view by pixels) as parallax: renew it
                self._key = _Key(grey, R, p, usable, t)
            return (self._z if self._z is not None else float("nan")), False
        flow = self._dis.calc(k.grey, grey, None)
        fl = flow[self._iy, self._ix]
        x2 = self.pts + fl
        c = np.hypot(x2[:, 0] - self.W / 2.0, x2[:, 1] - self.H / 2.0) <= self.centre_px
        sel = k.ok & c
        if sel.sum() >= self.min_points:
            X, sin, gap = triangulate_midpoint(k.p, self._rays(self.pts[sel], k.R), p,
                                               self._rays(x2[sel], R))
            z2 = (X - p) @ R[:, 2]
            z1 = (X - k.p) @ k.R[:, 2]
            # epipolar consistency: the rays of a static point meet; tissue that the
            # instruments moved between the two frames does not (gap in px at its depth)
            with np.errstate(divide="ignore", invalid="ignore"):
                gap_px = gap * self.K[0, 0] / np.maximum(z2, 1e-6)
            good = (np.isfinite(z2) & (z2 > 0.005) & (z1 > 0.005) & (sin >= self.min_sin)
                    & (gap_px <= self.max_gap_px))
            if good.sum() >= self.min_points:
                self._z = float(np.median(z2[good]))
                measured = True
            if self.debug:
                print(f"kt: baseline {np.linalg.norm(p - k.p) * 1000:.1f} mm, n {sel.sum()} good {good.sum()} "
                      f"z p25/50/75 {np.percentile(z2[good], [25, 50, 75]) * 1000 if good.any() else None} "
                      f"flow med {np.median(np.hypot(fl[sel, 0], fl[sel, 1])):.1f} sin med {np.median(sin):.3f}")
        if self.debug:
            self.last_pair = (k, R, p, fl, sel)
        self._key = _Key(grey, R, p, usable, t)
        return (self._z if self._z is not None else float("nan")), measured

    @staticmethod
    def scale_K(K: np.ndarray, in_size: tuple[int, int], work_size: tuple[int, int]) -> np.ndarray:
        sx = work_size[0] / in_size[0]
        sy = work_size[1] / in_size[1]
        K = np.asarray(K, float).reshape(3, 3).copy()
        K[0, :] *= sx
        K[1, :] *= sy
        return K


def camera_axial_travel(t: np.ndarray, joint_t: np.ndarray, joint_q: np.ndarray,
                        urdf_path: str | Path | None = None,
                        joint_names: Sequence[str] | None = None) -> np.ndarray:
    """s(t): the camera's travel along its own optical axis (m, forward positive, s(t0) = 0).

    Pose of each frame from the latest joint state at or before it (forward kinematics);
    s accumulates (p_i - p_{i-1}) . z_axis_i, so it is exact for advance / retreat and
    insensitive to sideways motion and rotation.
    """
    t = np.asarray(t, float)
    jt = np.asarray(joint_t, float)
    jq = np.asarray(joint_q, float)
    names = list(joint_names) if joint_names else [f"joint{k}" for k in range(1, jq.shape[1] + 1)]
    ps = PoseSource(urdf_path, names)
    idx = np.clip(np.searchsorted(jt, t + 1e-6, side="right") - 1, 0, len(jt) - 1)
    s = np.zeros(t.size)
    prev = None
    for i, j in enumerate(idx):
        R, p = ps.pose(jq[j])
        if prev is not None:
            s[i] = s[i - 1] + float((p - prev) @ R[:, 2])
        prev = p
    return s


def fused_log_depth(t: np.ndarray, travel: np.ndarray, logz_img: np.ndarray, motion_ok: np.ndarray,
                    window_s: float = 0.5, min_travel_m: float = 0.002) -> tuple[np.ndarray, float]:
    """log z(t) = log(Z0 - s(t)): the camera's axial travel s from the kinematics, with the
    unknown start distance Z0 from the images.

    Over windows of ``window_s`` in which the camera travelled >= ``min_travel_m`` along its
    axis with valid image motion, the image cue says d log z = -ds / z, so each window gives
    z = -ds / d log z~ and Z0 = s + z; Z0 is the travel-weighted median of those.  Returns
    (log z, Z0); Z0 is NaN (and log z the image cue) when no window qualifies.
    """
    t = np.asarray(t, float)
    s = np.asarray(travel, float)
    lz = np.asarray(logz_img, float)
    ok = np.asarray(motion_ok, bool)
    if t.size < 3:
        return lz.copy(), float("nan")
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(window_s / dt)))
    z0s, w = [], []
    for i in range(0, t.size - k, max(1, k // 2)):
        j = i + k
        ds = s[j] - s[i]
        dl = lz[j] - lz[i]
        if abs(ds) < min_travel_m or not ok[i:j + 1].all() or dl * ds >= 0:
            continue
        z = -ds / dl
        if 0.005 < z < 0.5:
            z0s.append(s[j] + z)
            w.append(abs(ds))
    if not z0s:
        return lz.copy(), float("nan")
    order = np.argsort(z0s)
    cw = np.cumsum(np.asarray(w)[order])
    z0 = float(np.asarray(z0s)[order][np.searchsorted(cw, cw[-1] / 2.0)])
    z = np.clip(z0 - s, 0.2 * z0, None)           # never through the tissue
    return np.log(z), z0
