"""Camera-response motion estimation (paper, Appendix A).

Per frame pair (I_t, I_{t+1}):
- background region R_bg = not M_tool  and  not M_border  and  M_vis, where M_tool is
  the tracker's instrument component (dilated), M_border a band along the image edge
  and the field stop, and M_vis the grid cells with enough texture for flow to be
  meaningful (a smoky or contaminated cell has none).  Frames whose R_bg is too small
  (heavy smoke, a large blob, a hard cut) are excluded: their increments are 0 and
  flagged invalid;
- dense optical flow (OpenCV DIS; the paper's "pre-trained estimator" is not
  available here) sampled on a grid inside R_bg;
- a robust fit by RANSAC (cv2.estimateAffinePartial2D: scale, rotation,
  translation).  The paper fits a pure 2D translation; the similarity model is
  used so that a zoom (depth change), which moves points radially, does not spoil
  the in-plane fit.  (du, dv) is the fitted image translation *at the image centre*
  (background image motion in working px per frame: the scene moving right is
  du > 0, i.e. the camera panning left), and its scale gives the depth cue
  d log s used by depth.py (log z decreases by d log s: magnification means
  the camera advanced).

Interval aggregation: Delta u = sum du, Delta v = sum dv over [t_s, t_e), and
Delta z = z~(t_e) - z~(t_s) from the filtered working-distance signal.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["MotionFit", "fit_similarity", "model_flow", "aggregate_motion"]


@dataclass
class MotionFit:
    ok: bool
    du: float = 0.0            # image translation at the centre (px / frame)
    dv: float = 0.0
    dlogs: float = 0.0         # log of the image scale change (> 0: magnification)
    rot: float = 0.0           # rotation (rad / frame)
    inlier_frac: float = 0.0
    n_points: int = 0
    M: np.ndarray | None = None  # 2x3 similarity, p_next = M @ [p, 1]

    @staticmethod
    def failed(n: int = 0) -> "MotionFit":
        return MotionFit(ok=False, n_points=n)


def fit_similarity(pts: np.ndarray, flow: np.ndarray, centre: tuple[float, float],
                   thresh_px: float, min_points: int, min_inlier_frac: float,
                   max_scale_step: float, rng_seed: int = 0) -> MotionFit:
    """RANSAC similarity fit of the background flow. ``pts``, ``flow``: N x 2 float32."""
    n = int(len(pts))
    if n < max(min_points, 3):
        return MotionFit.failed(n)
    src = np.ascontiguousarray(pts, np.float32)
    dst = np.ascontiguousarray(pts + flow, np.float32)
    cv2.setRNGSeed(rng_seed)
    M, inl = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC,
                                         ransacReprojThreshold=float(thresh_px),
                                         maxIters=200, confidence=0.99, refineIters=10)
    if M is None or inl is None:
        return MotionFit.failed(n)
    frac = float(inl.mean())
    a, b = float(M[0, 0]), float(M[1, 0])
    s = math.hypot(a, b)
    if not (frac >= min_inlier_frac and s > 0 and abs(math.log(s)) <= max_scale_step):
        return MotionFit.failed(n)
    cx, cy = centre
    du = float(M[0, 0] * cx + M[0, 1] * cy + M[0, 2] - cx)
    dv = float(M[1, 0] * cx + M[1, 1] * cy + M[1, 2] - cy)
    return MotionFit(ok=True, du=du, dv=dv, dlogs=math.log(s), rot=math.atan2(b, a),
                     inlier_frac=frac, n_points=n, M=M)


def model_flow(fit: MotionFit, pts: np.ndarray) -> np.ndarray:
    """Flow the fitted camera motion predicts at ``pts`` (zeros when the fit failed)."""
    if not fit.ok or fit.M is None:
        return np.zeros_like(pts, dtype=np.float32)
    M = fit.M
    x, y = pts[:, 0], pts[:, 1]
    fx = M[0, 0] * x + M[0, 1] * y + M[0, 2] - x
    fy = M[1, 0] * x + M[1, 1] * y + M[1, 2] - y
    return np.stack([fx, fy], axis=1).astype(np.float32)


def aggregate_motion(t: np.ndarray, du: np.ndarray, dv: np.ndarray, z_f: np.ndarray,
                     t_s: float, t_e: float) -> tuple[float, float, float]:
    """(Delta u, Delta v, Delta z) over [t_s, t_e].

    du[i], dv[i] are the increments from frame i-1 to frame i (du[0] = 0), so the
    sum over frames i with t_s < t[i] <= t_e is the motion from t_s to t_e.
    """
    t = np.asarray(t, float)
    sel = (t > t_s + 1e-9) & (t <= t_e + 1e-9)
    d_u = float(np.sum(du[sel]))
    d_v = float(np.sum(dv[sel]))
    zs = float(np.interp(t_s, t, z_f))
    ze = float(np.interp(t_e, t, z_f))
    return d_u, d_v, ze - zs
