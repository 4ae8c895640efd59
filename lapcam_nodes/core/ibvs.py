"""IBVS with the RCM constraint (Appendix B of the paper), ROS-free.

The law, for x = [qdot; lam_dot] (n + 1 unknowns):

    x = J# diag(K_f, K_rcm) e_t + (I - J# J) omega
    e_t = [f_d - f ; p_trocar - p_rcm]                       (pixels; metres)
    J   = [[J_v, 0] ; J_rcm]                                 (5 x (n+1))
    J_v = diag(fx, fy) J_int(x_d, y_d, z_d) J_cam            (pixel velocity per qdot)
    omega = (0, ..., 0, k_lambda (lam_d - lam))              (penetration regulation)

Signs: J_int is the interaction matrix of a static point seen by a moving camera
(fdot = J_int xi_c), so J x ~= K e makes fdot ~= K_f (f_d - f): the feature moves
toward f_d. The tests check this in closed loop.

Motion limits are NOT enforced here: the QP safety filter (safety_filter.py) is the
one place that does that. This module only produces the reference command.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv as _dposv, dpotrf as _dpotrf, dsyevd as _dsyevd


def interaction_matrix(x: float, y: float, z: float) -> np.ndarray:
    """J_int (2x6) of a point at normalised image coordinates (x, y) and depth z.

    Velocity order is v then omega (camera twist in the camera frame), as in the paper.
    """
    iz = 1.0 / z
    return np.array([
        [-iz, 0.0, x * iz, x * y, -(1.0 + x * x), y],
        [0.0, -iz, y * iz, 1.0 + y * y, -x * y, -x],
    ])


def pixel_to_normalized(f, K) -> np.ndarray:
    """K^-1 [u, v, 1]: normalised coordinates (x, y) of pixel(s) f, shape (2,) or (N, 2)."""
    f = np.asarray(f, dtype=float)
    K = np.asarray(K, dtype=float)
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    y = (f[..., 1] - cy) / fy
    x = (f[..., 0] - cx - s * y) / fx
    return np.stack([x, y], axis=-1)


def rcm_point(p_i, p_ip1, lam: float) -> np.ndarray:
    """p_rcm = p_i + lam (p_{i+1} - p_i): the point of the shaft meant to sit in the trocar."""
    p_i = np.asarray(p_i, dtype=float)
    return p_i + lam * (np.asarray(p_ip1, dtype=float) - p_i)


def rcm_jacobian(J_i, J_ip1, p_i, p_ip1, lam: float) -> np.ndarray:
    """J_rcm (3 x (n+1)) = [J_i + lam (J_{i+1} - J_i), p_{i+1} - p_i]; p_rcm_dot = J_rcm [qdot; lam_dot]."""
    J_i = np.asarray(J_i, dtype=float)
    out = np.empty((3, J_i.shape[1] + 1))
    out[:, :-1] = J_i + lam * (np.asarray(J_ip1, dtype=float) - J_i)
    out[:, -1] = np.asarray(p_ip1, dtype=float) - np.asarray(p_i, dtype=float)
    return out


def damped_pinv(J: np.ndarray, damping: float, threshold: float = 0.0) -> np.ndarray:
    """Damped least-squares inverse V diag(s / (s^2 + mu^2)) U^T.

    threshold = 0: classic constant damping, mu^2 = damping.
    threshold > 0: damping only near a singularity (Nakamura-Hanafusa style),
    mu^2 = damping (1 - (s_min / threshold)^2) when s_min < threshold, else 0.
    Why: a constant mu^2 biases every cycle (J J# != I, e.g. 4 % on a singular value
    of 0.05 with mu^2 = 1e-4, leaking the null-space term into the tasks), while the
    adaptive one is the exact pseudo-inverse in the normal workspace and still
    bounds ||J#|| <= max(1 / threshold, 1 / (2 sqrt(damping))) as s_min -> 0
    (50 with the defaults 1e-4 and 0.02).
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    if threshold > 0.0:
        s_min = s[-1]
        mu2 = damping * (1.0 - (s_min / threshold) ** 2) if s_min < threshold else 0.0
    else:
        mu2 = damping
    den = s * s + mu2
    inv = np.divide(s, den, out=np.zeros_like(s), where=den > 0.0)
    return (Vt.T * inv) @ U.T


@dataclass
class IbvsRcmGains:
    """Gains of the law; the defaults are the shipped ones (config/controller.yaml documents each)."""

    k_f: tuple[float, float] = (1.5, 1.5)             # 1/s, pixel error gains (K_f diagonal)
    k_rcm: tuple[float, float, float] = (5.0, 5.0, 5.0)  # 1/s, RCM error gains (K_rcm diagonal)
    k_lambda: float = 3.0                             # 1/s, penetration regulation (null space, or the
                                                      # depth row while directions drive)
    k_joint_limits: float = 0.0                       # 1/s, null-space push away from joint limits (0 = paper)
    lambda_weight: float = 10.0                       # cost of lam_dot against qdot in J#'s minimum norm;
                                                      # > 1 stops the RCM rows from sliding lambda (depth)
                                                      # to centre the image. 1 = the paper's plain J#
    damping: float = 1e-4                             # mu^2 (max) of the damped pseudo-inverse (task-scaled J)
    singular_threshold: float = 0.02                  # damping starts below this smallest singular value
                                                      # (task-scaled J: 0.05 at home, >= 0.02 over q_home
                                                      # +- 0.3 rad); 0 = constant damping
    roll_rate: float = 0.35                           # rad/s about the optical axis for droll = +-1 (the
                                                      # roll row, used only when a command has a roll axis)


@dataclass
class LawOutput:
    qdot: np.ndarray   # (n,) rad/s
    lam_dot: float     # 1/s
    J: np.ndarray      # (5, n+1) augmented Jacobian [[J_v, 0]; J_rcm] (pixel rows in px), without
                       # the depth row
    e_t: np.ndarray    # (5,) [f_d - f (px); p_trocar - p_rcm (m)]


class IbvsRcmLaw:
    """[qdot; lam_dot] = J# diag(K_f, K_rcm) e_t + (I - J# J) omega.

    The pseudo-inverse is taken of the task-scaled Jacobian W J with
    W = diag(1/fx, 1/fy, 1, 1, 1) (pixel rows in normalised image units, so both tasks
    have comparable magnitudes), J# = (W J)#_damped W. Away from singularities this
    is exactly J's pseudo-inverse (row scaling does not change the minimum-norm
    solution of a full-row-rank system); the scaling only makes `damping` mean the
    same thing for both tasks.

    ``hold_depth=True`` adds a sixth task row lam_dot = k_lambda (lam_d - lam): the depth is
    then a task, not a null-space wish.  Used for direction commands (voice, predictor):
    there f_d moves every cycle, and in the paper's law the minimum-norm solution of the
    feature + RCM rows slides the shaft through the trocar to do it (measured on kinematics:
    2 s of "left" took the camera 46 mm closer to the tissue; with the row, 1.8 mm:
    tests/test_controller_core.py).  The reactive baseline keeps the paper's law.

    ``droll`` adds a seventh row, the camera's rotation rate about its optical axis
    omega_z = droll * roll_rate: the feature + RCM task leaves that roll free (it drifts as
    the scope pivots), and roll levelling (strategy C8) needs to drive it; droll = 0 holds it.
    """

    def __init__(self, gains: IbvsRcmGains | None = None):
        self.gains = gains if gains is not None else IbvsRcmGains()
        g = self.gains
        # per-cycle constants and buffers, built once: the law runs at 100 Hz and its arrays are
        # tiny, so numpy's per-call overhead and allocations, not arithmetic, are the cost
        self._gain_l = [float(g.k_f[0]), float(g.k_f[1]), float(g.k_rcm[0]), float(g.k_rcm[1]), float(g.k_rcm[2])]
        self._bufs: dict = {}   # (n, rows, fx, fy) -> preallocated buffers of that problem size

    def _buffers(self, n: int, rows: int, fx: float, fy: float):
        key = (n, rows, fx, fy)
        b = self._bufs.get(key)
        if b is None:
            w = np.array([1.0 / fx, 1.0 / fy, 1.0, 1.0, 1.0, 1.0, 1.0])[:rows]
            c = np.ones(n + 1)
            c[-1] = 1.0 / self.gains.lambda_weight   # weighted minimum norm: J# = C (W J C)# W
            b = self._bufs[key] = dict(
                w=w, c=c, wc=w[:, None] * c[None, :], J=np.zeros((rows, n + 1)), A=np.empty((rows, n + 1)),
                G=np.empty((rows, rows)), Gs=np.empty((rows, rows)), eye=np.eye(rows),
                thr2_eye=(self.gains.singular_threshold ** 2) * np.eye(rows),
                r=np.empty(rows), omega=np.zeros(n + 1), w_l=w.tolist())
            if len(self._bufs) > 16:           # a camera model that keeps changing: do not grow
                self._bufs = {key: b}
        return b

    def _solve(self, b: dict, r: np.ndarray) -> np.ndarray:
        """y = A# r for the scaled A (buffers b): the damped pseudo-inverse as
        A^T (A A^T + mu^2 I)^-1, which equals V diag(s / (s^2 + mu^2)) U^T (damped_pinv) and
        costs two small Cholesky factorisations instead of an SVD: A A^T - threshold^2 I is
        positive definite exactly when s_min > threshold (mu^2 = 0); only below it are the
        eigenvalues computed for mu^2. Falls back to the SVD when a factorisation fails."""
        g = self.gains
        A, G = b["A"], b["G"]
        np.dot(A, A.T, out=G)
        # G is symmetric: LAPACK gets G.T, the same matrix already in Fortran order (f2py would
        # copy a C-ordered array first), and may factor it in place (G is rebuilt every call)
        thr = g.singular_threshold
        if thr > 0.0:
            Gs = b["Gs"]
            np.subtract(G, b["thr2_eye"], out=Gs)
            _, info = _dpotrf(Gs.T, lower=0, clean=0, overwrite_a=1)
            if info == 0:
                mu2 = 0.0
            else:
                ev, _, info = _dsyevd(G, compute_v=0)
                s_min = math.sqrt(max(float(ev[0]), 0.0)) if info == 0 else 0.0
                mu2 = g.damping * (1.0 - (s_min / thr) ** 2) if s_min < thr else 0.0
        else:
            mu2 = g.damping
        if mu2 > 0.0:
            Gd = b["Gs"]
            np.add(G, mu2 * b["eye"], out=Gd)
        else:
            Gd = G
        _, y, info = _dposv(Gd.T, r, lower=0, overwrite_a=1, overwrite_b=0)
        if info != 0:   # singular without damping (damping 0 at a singularity): the SVD form
            return damped_pinv(A, g.damping, thr).dot(r)
        return A.T.dot(y)

    def compute(self, kin, K, f, f_d, z_d: float, lam: float, lam_d: float, p_trocar,
                q=None, q_lower=None, q_upper=None, hold_depth: bool = False, droll: int | None = None,
                J_rcm=None, p_rcm=None) -> LawOutput:
        """kin: an updated ScopeKinematics (or anything with p_base, p_tip, J_base, J_tip, J_cam).
        ``droll`` (not None) adds the roll row omega_z = droll * roll_rate (camera frame).
        ``J_rcm``, ``p_rcm``: the RCM Jacobian and point at lam when the caller has them already
        (the controller computes them once per cycle). LawOutput.J is a view of a buffer that the
        next compute overwrites."""
        g = self.gains
        J_cam = kin.J_cam
        n = J_cam.shape[1]
        (fx, s_k, cx), (_, fy, cy) = np.asarray(K, dtype=float)[:2].tolist()
        fu, fv = float(f[0]), float(f[1])
        fdu, fdv = float(f_d[0]), float(f_d[1])
        rows = 5 + bool(hold_depth) + (droll is not None)
        b = self._buffers(n, rows, fx, fy)
        J = b["J"]

        # pixel_to_normalized and interaction_matrix, inline (scalars), then K[:2, :2] J_int
        y_d = (fdv - cy) / fy
        x_d = (fdu - cx - s_k * y_d) / fx
        iz = 1.0 / z_d
        # rows r0 = (-iz, 0, x iz, x y, -(1 + x^2), y), r1 = (0, -iz, y iz, 1 + y^2, -x y, -x) of J_int;
        # K[:2, :2] J_int = [fx r0 + s r1; fy r1], written out
        a2, a3, a4 = x_d * iz, x_d * y_d, -(1.0 + x_d * x_d)
        c2, c3, c4 = y_d * iz, 1.0 + y_d * y_d, -x_d * y_d
        Ji = np.array(((fx * -iz + s_k * 0.0, fx * 0.0 + s_k * -iz, fx * a2 + s_k * c2, fx * a3 + s_k * c3,
                        fx * a4 + s_k * c4, fx * y_d + s_k * -x_d),
                       (fy * 0.0, fy * -iz, fy * c2, fy * c3, fy * c4, fy * -x_d)))
        J[:2, :n] = Ji.dot(J_cam)                              # pixel velocity per qdot
        p_b = kin.p_base
        if J_rcm is None:
            p_t, J_b = kin.p_tip, kin.J_base
            np.subtract(kin.J_tip, J_b, out=J[2:5, :n])
            J[2:5, :n] *= lam
            J[2:5, :n] += J_b                                  # rcm_jacobian, in place
            J[2:5, n] = p_t - p_b
            p_rcm = p_b + lam * J[2:5, n]
        else:
            J[2:5] = J_rcm
        if hold_depth:
            J[5, n] = 1.0
        if droll is not None:
            J[rows - 1, :n] = J_cam[5]                          # rotation about the optical axis

        c0, c1, c2 = np.asarray(p_trocar, dtype=float).tolist()
        r0, r1, r2 = np.asarray(p_rcm, dtype=float).tolist()
        e_t = np.array((fdu - fu, fdv - fv, c0 - r0, c1 - r1, c2 - r2))   # p_trocar - rcm_point

        # finiteness by Python sums (a numpy reduction costs more than the 40 additions)
        if not (math.isfinite(sum(J.ravel().tolist()) + sum(e_t.tolist())) and math.isfinite(lam_d - lam)):
            # Garbage in (e.g. a NaN feature): NaN out, which the safety filter rejects
            # (hold), rather than an exception from the factorisation in the control loop.
            nan = np.full(n, np.nan)
            return LawOutput(qdot=nan, lam_dot=math.nan, J=J[:5], e_t=e_t)
        # the task's right-hand side as floats (K e_t, then the depth and roll rows)
        k = self._gain_l
        rhs = [k[0] * (fdu - fu), k[1] * (fdv - fv), k[2] * (c0 - r0), k[3] * (c1 - r1), k[4] * (c2 - r2)]
        if hold_depth:
            rhs.append(g.k_lambda * (lam_d - lam))
        if droll is not None:
            rhs.append(droll * g.roll_rate)
        # Null-space term (I - J# J) omega: lambda toward lambda_d (the paper) and,
        # optionally, joints toward mid-range (also valid with the weighted J#, whose
        # projector is C (I - (WJC)# WJC) C^-1). x = J# rhs + (I - J# J) omega
        #                                           = J# (rhs - J omega) + omega.
        omega = b["omega"]
        omega[-1] = 0.0 if hold_depth else g.k_lambda * (lam_d - lam)
        joint_term = g.k_joint_limits > 0 and q is not None
        if joint_term:
            # -grad of sum(((q - mid) / range)^2): toward mid-range, only where it costs no task.
            mid, rng = 0.5 * (q_upper + q_lower), (q_upper - q_lower)
            omega[:n] = -g.k_joint_limits * 2.0 * (np.asarray(q) - mid) / rng ** 2 * rng.mean()
        if joint_term:
            r = b["r"]
            np.subtract(rhs, J.dot(omega), out=r)
            r *= b["w"]
        else:   # omega has only its lambda entry: J omega is J's last column times it
            om = -omega[-1]
            w = b["w_l"]
            if om != 0.0:
                r = np.array([(jn * om + h) * wi for jn, h, wi in zip(J[:, n].tolist(), rhs, w)])
            else:
                r = np.array([h * wi for h, wi in zip(rhs, w)])
        np.multiply(J, b["wc"], out=b["A"])                   # W J C
        x = self._solve(b, r)
        x *= b["c"]
        x += omega
        if joint_term:
            omega[:n] = 0.0
        return LawOutput(qdot=x[:n], lam_dot=float(x[-1]), J=J[:5], e_t=e_t)
