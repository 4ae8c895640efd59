"""Working distance from images *and* the arm's joint states (kinematic context).

z(t) of the paper is the distance to the tissue at the image centre.  It changes for
two reasons: the scope moves along its axis (advance / retreat), and the view pans
over tissue that is nearer or farther (a fold, a slope).  The image's scale change
(signals.py) sees the first only; on the simulated procedures about a fifth of the
true depth events are of the second kind.  With the camera poses from the joint
states (forward kinematics of the arm + scope URDF, lapcam_nodes.core.kinematics):

- ``camera_track`` + ``axial_travel``: the camera's positions and optical axes, and s(t),
  its travel along its own axis.
- ``plane_parallax``: per frame pair, the inverse depth of the tissue at the image
  centre from motion parallax.  The rotation between the frames is known, so the flow
  left after removing it is rho(x) (t_xy - x t_z): proportional to the inverse depth
  rho of each point.  rho(x, y) = a + b x + c y is the inverse depth of a plane, fitted
  by weighted, iteratively trimmed least squares over the textured background (off the
  instruments, weighted towards the centre); a = 1 / z at the centre.  A pivot about the
  trocar always translates the lens, so every pan measures.
- ``surface_offset_smoother``: y = z + s is where the tissue under the centre lies along
  the axis; it changes only when the viewed point moves over the tissue.  A Kalman
  filter + RTS smoother on y (process noise proportional to the viewed point's lateral
  travel, measurements 1/rho + s with an error model from the parallax in pixels,
  outliers down-weighted in re-weighting passes) gives
  z(t) = y(t) - s(t): exact along the axis, and following the relief while panning.
- ``fused_log_depth``: the older z = Z0 - s(t) (Z0 from the image scale), the fallback
  when no parallax was measured (a bag without camera info, a scope that never pans).

Without joint states or camera info the parser falls back to the image-only cue.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from lapcam_nodes.core import npstats

__all__ = ["PoseSource", "pose_source", "ParallaxFit", "plane_parallax", "parallax_rel_sd", "scale_K",
           "camera_track", "axial_travel", "surface_offset_smoother", "fused_log_depth"]


class PoseSource:
    """Camera pose (R, p) in the robot base frame from joint positions (Pinocchio)."""

    def __init__(self, urdf_path: str | Path | None, joint_names: Sequence[str]) -> None:
        from lapcam_nodes.core.kinematics import DEFAULT_URDF, ScopeKinematics

        self.kin = ScopeKinematics(urdf_path or DEFAULT_URDF, list(joint_names))
        m = self.kin.model
        # the model's q index of each given joint, and the camera frame (ScopeKinematics' default)
        self._perm = np.array([m.idx_qs[m.getJointId(j)] for j in self.kin.joint_names])
        self._q = np.zeros(m.nq)
        self._fid_cam = m.getFrameId("camera_optical")

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of the camera frame only (no Jacobians: the parser needs none)."""
        import pinocchio as pin

        q = np.asarray(q, float)
        if q.shape != self._perm.shape:
            raise ValueError(f"q must have shape {self._perm.shape}, got {q.shape}")
        self._q[self._perm] = q
        m, d = self.kin.model, self.kin.data
        pin.forwardKinematics(m, d, self._q)
        M = pin.updateFramePlacement(m, d, self._fid_cam)
        return M.rotation.copy(), M.translation.copy()


_POSE_SOURCES: dict[tuple, PoseSource] = {}


def pose_source(urdf_path: str | Path | None, joint_names: Sequence[str]) -> PoseSource:
    """A PoseSource, built once per (URDF, joints) in a process: building the model takes
    about 0.1 s, a few per cent of a short bag's parse."""
    key = (str(urdf_path or ""), tuple(joint_names))
    ps = _POSE_SOURCES.get(key)
    if ps is None:
        ps = _POSE_SOURCES[key] = PoseSource(urdf_path, joint_names)
    return ps


def scale_K(K: np.ndarray, in_size: tuple[int, int], work_size: tuple[int, int]) -> np.ndarray:
    """K of the recorded frames rescaled to the working resolution."""
    K = np.asarray(K, float).reshape(3, 3).copy()
    K[0, :] *= work_size[0] / in_size[0]
    K[1, :] *= work_size[1] / in_size[1]
    return K


@dataclass
class ParallaxFit:
    rho: float = float("nan")        # inverse depth at the image centre (1/m), frame 1
    n: int = 0                       # points kept
    parallax_px: float = 0.0         # median translational flow the fit explained (px)
    dz_next: float = float("nan")    # the fitted plane's distance along frame 2's optical axis minus
                                     # 1 / rho (m): how the working distance changes, relief included


def plane_parallax(pts: np.ndarray, flow: np.ndarray, K: np.ndarray, R21: np.ndarray,
                   t21: np.ndarray, weights: np.ndarray | None = None, min_points: int = 40,
                   min_parallax_px: float = 0.3, trim_px: float = 0.6, iters: int = 3,
                   z_range_m: tuple[float, float] = (0.005, 0.3)) -> ParallaxFit:
    """Inverse depth at the image centre from the flow between two frames of known motion.

    pts, flow: N x 2 (px, frame 1 -> 2); X_2 = R21 X_1 + t21 (camera frames, OpenCV axes).
    Fails (rho NaN) with fewer than ``min_points`` points, a translation too small to give
    ``min_parallax_px`` of parallax at the fitted depth, or a depth outside ``z_range_m``.
    No standard error is returned: the fit's own is far too optimistic (flow errors are
    spatially correlated, tissue is not a plane); the smoother models the error from
    ``parallax_px`` instead (``parallax_rel_sd``).
    """
    pts = np.asarray(pts, float)
    flow = np.asarray(flow, float)
    n = len(pts)
    if n < min_points:
        return ParallaxFit(n=n)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x = (pts[:, 0] - cx) / fx
    y = (pts[:, 1] - cy) / fy
    X = np.column_stack([x, y, np.ones(n)]) @ np.asarray(R21, float).T
    xr, yr = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
    t = np.asarray(t21, float)
    # first order in rho: x_2 = x_rot + rho (t_xy - x_rot t_z) / X_z
    bx = (t[0] - xr * t[2]) / X[:, 2]
    by = (t[1] - yr * t[2]) / X[:, 2]
    # residual flow after the rotation, in px
    rx = (x + flow[:, 0] / fx - xr) * fx
    ry = (y + flow[:, 1] / fy - yr) * fy
    A = np.empty((2 * n, 3))          # the rows [b fx, b fx x, b fx y] of x, then of y (C order)
    bfx, bfy = bx * fx, by * fy
    A[:n, 0], A[:n, 1], A[:n, 2] = bfx, bfx * x, bfx * y
    A[n:, 0], A[n:, 1], A[n:, 2] = bfy, bfy * x, bfy * y
    r = np.concatenate([rx, ry])
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    keep = np.isfinite(r[:n]) & np.isfinite(r[n:]) & (w > 0)
    coef = None
    for _ in range(iters):
        if keep.sum() < min_points:
            return ParallaxFit(n=int(keep.sum()))
        wk = w * keep
        ww = np.concatenate([wk, wk])
        Aw = A * ww[:, None]
        N = A.T @ Aw
        try:
            coef = np.linalg.solve(N, Aw.T @ r)
        except np.linalg.LinAlgError:
            return ParallaxFit(n=int(keep.sum()))
        e = r - A @ coef
        em = np.hypot(e[:n], e[n:])
        mad = float(npstats.median(em[keep]))
        keep = keep & (em <= max(trim_px, 3.0 * mad))
    if coef is None or keep.sum() < min_points:
        return ParallaxFit(n=int(keep.sum()))
    rho = float(coef[0])
    par = float(npstats.median(np.hypot(bfx[keep], bfy[keep]))) * abs(rho)
    if (not np.isfinite(rho) or par < min_parallax_px
            or not 1.0 / z_range_m[1] <= rho <= 1.0 / z_range_m[0]):
        return ParallaxFit(n=int(keep.sum()), parallax_px=par)
    return ParallaxFit(rho, int(keep.sum()), par, _plane_dz(coef, R21, t))


def _plane_dz(coef: np.ndarray, R21: np.ndarray, t21: np.ndarray) -> float:
    """Frame 1's plane 1/Z = a + b x + c y is n . X = 1 with n = (b, c, a); frame 2's optical axis
    is the ray C + l d (C = -R21^T t21, d = R21^T e_z) in frame 1, so it meets the plane at
    l = (1 - n . C) / (n . d): frame 2's working distance by frame 1's plane. Minus 1 / a: the
    change, axial travel and relief under a pan together. NaN for a ray nearly along the plane."""
    R21 = np.asarray(R21, float)
    nvec = np.array([coef[1], coef[2], coef[0]], float)
    C, d = -R21.T @ np.asarray(t21, float), R21[2]
    nd = float(nvec @ d)
    if not np.isfinite(nd) or nd <= 0.2 * coef[0]:
        return float("nan")
    return float((1.0 - nvec @ C) / nd - 1.0 / coef[0])


def parallax_rel_sd(parallax_px: np.ndarray, flow_noise_px: float = 0.3, rel_floor: float = 0.03
                    ) -> np.ndarray:
    """Relative error of a parallax depth: a systematic flow error of ``flow_noise_px`` against
    the parallax it distorts, plus a floor (the tissue is not a plane)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.hypot(flow_noise_px / np.asarray(parallax_px, float), rel_floor)


def _finite_joint_states(joint_t: np.ndarray, joint_q: np.ndarray, joint_names: Sequence[str] | None
                         ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The joint states whose every value is finite (the pose holds over the others), and the
    joint names (joint1..jointN when the bag gave none)."""
    jt = np.asarray(joint_t, float)
    jq = np.asarray(joint_q, float)
    if jq.ndim != 2 or jq.shape[0] != jt.size:
        return np.zeros(0), np.zeros((0, 0)), []
    valid = np.isfinite(jt) & np.isfinite(jq).all(axis=1)
    names = list(joint_names) if joint_names else [f"joint{k}" for k in range(1, jq.shape[1] + 1)]
    return jt[valid], jq[valid], names


def camera_track(t: np.ndarray, joint_t: np.ndarray, joint_q: np.ndarray,
                 urdf_path: str | Path | None = None, joint_names: Sequence[str] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Camera position p (N x 3) and optical axis a (N x 3) at each frame time, from the
    latest valid joint state at or before it (forward kinematics).  Joint states with a
    non-finite value are skipped (the pose holds over them); none valid: ValueError."""
    t = np.asarray(t, float)
    jt, jq, names = _finite_joint_states(joint_t, joint_q, joint_names)
    if jt.size == 0:
        raise ValueError("no finite joint state")
    ps = pose_source(urdf_path, names)
    idx = np.clip(np.searchsorted(jt, t + 1e-6, side="right") - 1, 0, len(jt) - 1)
    P = np.zeros((t.size, 3))
    Ax = np.zeros((t.size, 3))
    for i, j in enumerate(idx):
        R, p = ps.pose(jq[j])
        P[i], Ax[i] = p, R[:, 2]
    return P, Ax


def camera_motion(joint_t: np.ndarray, joint_q: np.ndarray, t_s: float, t_e: float,
                  urdf_path: str | Path | None = None, joint_names: Sequence[str] | None = None
                  ) -> tuple[float, float, float] | None:
    """The camera's own motion over [t_s, t_e]: (pan_x, pan_y, axial). pan: its optical axis at
    t_e seen from its frame at t_s, as the angles (rad) toward +x (the view moves right) and +y
    (the view moves down); axial: its travel along the optical axis of t_s (m, + forward: an
    advance). None without a finite joint state at or before t_s. Unlike the image's background
    motion and the parallax depth, it does not move with the tissue, the instruments or the
    relief under the view."""
    jt, jq, names = _finite_joint_states(joint_t, joint_q, joint_names)
    if jt.size == 0 or t_s < jt[0] - 1e-6:
        return None
    ps = pose_source(urdf_path, names)
    i_s, i_e = (int(np.searchsorted(jt, t + 1e-6, side="right") - 1) for t in (t_s, t_e))
    (R_s, p_s), (R_e, p_e) = ps.pose(jq[i_s]), ps.pose(jq[i_e])
    a = R_s.T @ R_e[:, 2]
    return float(np.arctan2(a[0], a[2])), float(np.arctan2(a[1], a[2])), float((p_e - p_s) @ R_s[:, 2])


def axial_travel(P: np.ndarray, Ax: np.ndarray) -> np.ndarray:
    """s: accumulated (p_i - p_{i-1}) . a_i (m, forward positive, s_0 = 0): exact for advance /
    retreat, insensitive to sideways motion and rotation."""
    s = np.zeros(len(P))
    if len(P) > 1:
        s[1:] = np.cumsum(np.einsum("ij,ij->i", np.diff(P, axis=0), Ax[1:]))
    return s


def surface_offset_smoother(P: np.ndarray, Ax: np.ndarray, rho: np.ndarray, rel_sd: np.ndarray,
                            slope: float = 1.0, floor_m: float = 2e-4, z_nominal: float | None = None,
                            outlier_sigma: float = 3.0, dz_next: np.ndarray | None = None,
                            dz_rel_sd: float = 0.0, dz_slope: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """z(t) (m) at the image centre from the axial travel and the parallax measurements.

    State y = z + s (the tissue's position along the axis, s = axial travel); it random-walks
    with a step of ``slope`` x the viewed point's sideways travel (plus ``floor_m`` per frame),
    and is measured as 1 / rho + s with a relative error ``rel_sd``.  Kalman filter, RTS smoother, and a second pass in which
    measurements beyond ``outlier_sigma`` get their variance inflated (three re-weighting passes).  Returns (z, sd of z);
    NaN everywhere when there is no measurement.

    With ``dz_next`` (per frame pair, `ParallaxFit.dz_next`) and ``dz_rel_sd`` > 0, each step of y
    is predicted from the pair's fitted plane, which sees the relief the view moves over: the
    step is dz_next + the axial travel of the step, with an error of ``dz_rel_sd`` x its size
    plus ``dz_slope`` x the viewed point's sideways travel (instead of ``slope`` x it).
    """
    n = len(P)
    s = axial_travel(P, Ax)
    ok = np.isfinite(rho) & (rho > 0) & np.isfinite(rel_sd)
    if n == 0 or not ok.any():
        return np.full(n, np.nan), np.full(n, np.nan)
    m = np.where(ok, 1.0 / np.where(ok, rho, 1.0), np.nan) + s
    zn = float(np.median(1.0 / rho[ok])) if z_nominal is None else z_nominal
    # sd of z = z x (relative sd of rho), with the typical z: a gross near outlier must not
    # earn a small variance from its own small depth
    R = np.where(ok, (zn * np.where(ok, rel_sd, 0.0)) ** 2, np.inf)
    view = P + zn * Ax                                         # the viewed point, roughly
    d = np.zeros(n)
    if n > 1:
        dv = np.diff(view, axis=0)
        d[1:] = np.linalg.norm(dv - np.einsum("ij,ij->i", dv, Ax[1:])[:, None] * Ax[1:], axis=1)
    Q = (slope * d) ** 2 + floor_m ** 2
    U = np.zeros(n)                                            # the predicted step of y into frame i
    if dz_next is not None and dz_rel_sd > 0 and n > 1:
        dzn = np.asarray(dz_next, float)
        step = dzn[:-1] + np.diff(s)
        use = np.isfinite(step) & (np.abs(step) < 0.5 * zn)
        U[1:] = np.where(use, step, 0.0)
        Q[1:] = np.where(use, (dz_rel_sd * U[1:]) ** 2 + (dz_slope * d[1:]) ** 2 + floor_m ** 2, Q[1:])

    def rts(Rm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y, Pv = np.zeros(n), np.zeros(n)
        yp, Pp = np.zeros(n), np.zeros(n)
        cur_y, cur_P = float(m[np.flatnonzero(ok)[0]]), 1.0        # 1 m^2: uninformative
        for i in range(n):
            cur_y += U[i]
            cur_P += Q[i]
            yp[i], Pp[i] = cur_y, cur_P
            if np.isfinite(Rm[i]):
                k = cur_P / (cur_P + Rm[i])
                cur_y += k * (m[i] - cur_y)
                cur_P *= 1.0 - k
            y[i], Pv[i] = cur_y, cur_P
        for i in range(n - 2, -1, -1):
            g = Pv[i] / Pp[i + 1]
            y[i] += g * (y[i + 1] - yp[i + 1])
            Pv[i] += g * g * (Pv[i + 1] - Pp[i + 1])
        return y, Pv

    Rk = R
    for _ in range(3):
        y, Pv = rts(Rk)
        with np.errstate(invalid="ignore"):
            z_res = np.abs(m - y) / np.sqrt(R + Pv)
        Rk = np.where(ok & (z_res > outlier_sigma), R * (z_res / outlier_sigma) ** 2, R)
    y, Pv = rts(Rk)
    z = y - s
    return z, np.sqrt(Pv)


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
