"""QP safety filter: the ONE place where motion limits are enforced.

Every cycle the IBVS-RCM law proposes x_ref = [qdot; lam_dot]; the filter returns
the command nearest to it (weighted least squares) that satisfies all limits:

    minimise    (x - x_ref)^T W (x - x_ref)
    subject to  joint velocity      |qdot_j| <= qdot_max_j
                joint position      qdot_j within [-brake(q_j - lower_j - margin, a_j),
                                                    brake(upper_j - margin - q_j, a_j)]
                joint acceleration  |qdot - qdot_prev| <= qddot_max dt
                penetration         lam_dot within [-brake(lam - lam_min, lam_ddot_max),
                                                     brake(lam_max - lam, lam_ddot_max)],
                                    |lam_dot| <= lam_dot_max
                tip speed           |(J_tip qdot)_k| <= v_tip / sqrt(3) per axis (=> ||J_tip qdot|| <= v_tip)
                workspace           n . J_tip qdot <= brake(b - n . p_tip, workspace_decel)
                                    for each half-space (n, b) (allowed side n . p <= b)
                RCM (equality)      J_rcm x = k_rcm (p_trocar - p_rcm)

Braking-aware position limits: brake(d, a) = a (sqrt(dt^2 + 2 d / a) - dt) is the
largest speed from which the remaining distance d still suffices to stop with
deceleration a (one step at that speed, then v^2 / 2a). Since brake(d, a) <= d / dt,
it implies the one-step linearised limits q + dt qdot <= upper - margin,
lam + dt lam_dot <= lam_max and n . (p_tip + dt J_tip qdot) <= b; and it is
recursively feasible (decelerating by a dt each step stays admissible). Why not the
plain one-step form: it lets a joint or the tip arrive at a limit at full speed and
then demands an instant stop that the acceleration limit forbids, so the QP turns
infeasible exactly when it matters (seen in closed loop against the tissue plane).
With a = inf, brake(d, a) = d / dt: the one-step form.

Recoverable limits: when the state is already beyond a position-type limit (joint
in its margin, lambda outside its box, tip inside a no-go half-space) d < 0 is
taken as 0: the constraint becomes "do not go deeper" (zero motion toward the
violation is allowed, moving out is). Without that, a state that starts inside the
margin would make every problem infeasible and the arm could never move out.

The solver (`SafetyLimits.qp_solver`, ROS parameter `limits.qp_solver`) is daqp by
default: a dual active-set method, set up once (`daqp.Model`) and updated every
cycle (f, A, bounds; H when the weights change), warm-started from the last active
set. An active-set method ends on a vertex with an exact equality-constrained solve,
so its answer is the optimum to rounding (about 1e-12 here), typically in 1-3
iterations and 15-50 us per cycle including the Python calls. When daqp reports a
numerical failure (cycling, iteration limit, a singular working set) or its answer
fails `check`, the cycle is solved again with OSQP (below) before anything holds;
daqp's "infeasible" is a certificate (an unbounded dual ray) and holds at once.

`qp_solver: osqp` selects OSQP (1.x API) as the primary solver: set up once with a
fixed sparsity pattern and updated every cycle (q, l, u, Px, Ax) with warm start, eps
1e-8, polishing on and max_iter bounded (2000, about 1 ms here). ADMM is slow on degenerate vertices
(nearly parallel active rows give multipliers far larger than x_ref, e.g. the tip
speed box against the RCM rows when lambda is near 1): when it stops at max_iter,
or its own polish fails, the filter polishes from OSQP's iterate itself
(primal-dual active-set steps, `_kkt_polish`) and keeps the result only with a KKT
certificate. The answer is then checked independently (`check`, computed from the
limits and the state, not from the QP matrices). Any failure (invalid input,
infeasible, solver status, check above tolerance) returns the hold command with
ok=False and the reason in `status`.

Hold command (documented choice): zero velocity when zero is reachable within
the acceleration bound, otherwise the decelerating command nearest to zero,
qdot_j = clip(0, qdot_prev_j - a dt, qdot_prev_j + a dt), so the fallback itself
respects the acceleration limit. The only exception is a joint that would cross
its hard (URDF) position limit during the step: it is clipped to stop at the
limit, the least acceleration violation that keeps the joint in range (the
margin exists to give room to brake). The hold never starts a motion in a new
direction and never exceeds |qdot_prev|. lam_dot is 0 in the hold (lambda is a
model variable with no inertia).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from lapcam_nodes.core.params import resolve_path
from lapcam_nodes.description import DEFAULT_URDF

_INF = 1e30  # OSQP's infinity (daqp's too)
QP_SOLVERS = ("daqp", "osqp")
_DAQP_EQUALITY = 5   # daqp sense flag: active + immutable


def urdf_joint_limits(urdf_path: str | Path = DEFAULT_URDF,
                      joint_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, velocity) of the named (default: all non-fixed) joints of a URDF.

    Plain XML parsing so that SafetyLimits() has URDF defaults without building a
    Pinocchio model.
    """
    path = resolve_path(urdf_path)
    joints = {}
    order = []
    for j in ET.parse(path).getroot().iter("joint"):
        if j.get("type") in ("fixed", "floating", "planar"):
            continue
        lim = j.find("limit")
        if lim is None:
            raise ValueError(f"joint {j.get('name')} has no <limit>")
        joints[j.get("name")] = (float(lim.get("lower", "-inf")), float(lim.get("upper", "inf")),
                                 float(lim.get("velocity", "inf")))
        order.append(j.get("name"))
    names = list(joint_names) if joint_names is not None else order
    arr = np.array([joints[nm] for nm in names])
    return arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy()


_NOT_A_PARAMETER = {"ros": False}


@dataclass
class SafetyLimits:
    """Motion limits; the defaults are the shipped ones (config/controller.yaml, ``limits.*``).

    Joint arrays left as None are read from `urdf_path` (qdot_max = velocity_scale * URDF
    velocity limit). ``stop_time_s`` > 0 then caps every joint speed at qddot_max x
    stop_time_s, so any stop at the acceleration limit (a hold, the arm side's watchdog)
    completes within it; the cap is applied here, so every way of building the limits gets it.
    """

    q_lower: np.ndarray | None = field(default=None, metadata=_NOT_A_PARAMETER)   # rad, hard joint limits
    q_upper: np.ndarray | None = field(default=None, metadata=_NOT_A_PARAMETER)   # rad
    qdot_max: np.ndarray | None = field(default=None, metadata=_NOT_A_PARAMETER)  # rad/s per joint
    velocity_scale: float = 0.5              # applied to the URDF velocity when qdot_max is None
    q_margin: float = 0.05                   # rad kept from each hard limit
    qddot_max: float = 2.0                   # rad/s^2 (scalar; an array per joint is accepted)
    stop_time_s: float = 0.08                # s: joint speed cap qddot_max x this (0 = no cap)
    v_tip_max: float = 0.05                  # m/s, scope tip speed
    lam_min: float = 0.2
    lam_max: float = 0.9
    lam_dot_max: float = 0.2                 # 1/s (0.2 * 0.38 m = 76 mm/s along the shaft)
    lam_ddot_max: float = 1.0                # 1/s^2, braking assumed near the lambda box (0.38 m/s^2)
    # No-go half-spaces n . p_tip <= b as flat (nx, ny, nz, b) rows (the ROS parameter is the
    # flattened list); default: the scope tip 15 mm above the tissue plane z = -0.085.
    # (n (3,), b) pairs are accepted too. `planes` holds them normalised.
    workspace: tuple = ((0.0, 0.0, -1.0, 0.07),)
    workspace_decel: float = 0.5             # m/s^2, tip braking assumed near a half-space
    k_rcm: float | tuple = field(default=5.0, metadata=_NOT_A_PARAMETER)  # 1/s, first-order RCM
                                             # correction: the law's K_rcm (ControllerParams sets it)
    rcm_tolerance: float = 0.005             # m: past this RCM error the filter holds (model not trusted)
    check_tolerance: float = 1e-6            # scaled by (1 + ||x||_inf)
    urdf_path: str = field(default=str(DEFAULT_URDF), metadata=_NOT_A_PARAMETER)   # (config/robot.yaml)
    joint_names: tuple | None = field(default=None, metadata=_NOT_A_PARAMETER)     # None: all, file order
    qp_solver: str = "daqp"                  # "daqp" (active set, exact) or "osqp" (ADMM + polish)

    def __post_init__(self):
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}, not {self.qp_solver!r}")
        if self.q_lower is None or self.q_upper is None or self.qdot_max is None:
            lo, hi, vel = urdf_joint_limits(self.urdf_path, self.joint_names)
            if self.q_lower is None:
                self.q_lower = lo
            if self.q_upper is None:
                self.q_upper = hi
            if self.qdot_max is None:
                self.qdot_max = self.velocity_scale * vel
        self.q_lower = np.asarray(self.q_lower, dtype=float)
        self.q_upper = np.asarray(self.q_upper, dtype=float)
        self.qdot_max = np.asarray(self.qdot_max, dtype=float)
        if self.stop_time_s > 0:
            self.qdot_max = np.minimum(self.qdot_max, np.asarray(self.qddot_max, dtype=float) * self.stop_time_s)
        planes = []
        for row in self.workspace:
            if len(row) == 4:
                nrm, b = np.asarray(row[:3], dtype=float), float(row[3])
            elif len(row) == 2:
                nrm, b = np.asarray(row[0], dtype=float), float(row[1])
            else:
                raise ValueError(f"workspace plane {row!r}: need (nx, ny, nz, b)")
            norm = float(np.linalg.norm(nrm))
            if nrm.shape != (3,) or not norm > 0 or not math.isfinite(b):
                raise ValueError(f"workspace plane {row!r}: need a non-zero normal and a finite b")
            planes.append((nrm / norm, b / norm))
        self.planes: list[tuple[np.ndarray, float]] = planes

    @classmethod
    def from_kinematics(cls, kin, velocity_scale: float = 0.5, **kw) -> "SafetyLimits":
        """Joint limits from a ScopeKinematics (the model actually in use)."""
        return cls(q_lower=kin.lower.copy(), q_upper=kin.upper.copy(),
                   qdot_max=velocity_scale * kin.velocity, velocity_scale=velocity_scale, **kw)


@dataclass
class FilterResult:
    x: np.ndarray            # (n+1,) [qdot; lam_dot]; the hold command when ok is False
    ok: bool
    status: str              # "solved", or why the hold was returned
    max_violation: float     # of the returned x per `check` (hold included)
    iterations: int = 0
    solver: str = ""         # which solver produced x ("daqp", "osqp"; "" for a hold)
    _active_fn: object = field(default=None, repr=False)
    _active: list | None = field(default=None, repr=False)

    @property
    def active(self) -> list:
        """Active inequality constraints, e.g. "qdot_max[2]". Named on first access only:
        naming them costs more than the solve, and the control loop never asks."""
        if self._active is None:
            self._active = self._active_fn() if self._active_fn is not None else []
        return self._active


def brake(d, a, dt: float):
    """Largest speed at distance d (clipped at 0) that can still stop within d at deceleration a.

    The root of dt v + v^2 / (2 a) = d, written as 2 d / (dt + sqrt(dt^2 + 2 d / a)) (no
    cancellation, and a = inf gives the one-step bound d / dt). a must be > 0.
    """
    d = np.maximum(d, 0.0)
    return 2.0 * d / (dt + np.sqrt(dt * dt + 2.0 * d / a))


def _brake1(d: float, a: float, dt: float) -> float:
    """`brake` for one scalar (math, not numpy: called on every cycle's answer)."""
    d = max(d, 0.0)
    return 2.0 * d / (dt + math.sqrt(dt * dt + 2.0 * d / a))


_max = np.maximum.reduce   # the ufunc's own reduce: one C call (ndarray.max goes through Python)
_sum = np.add.reduce


def _all_finite(a: np.ndarray) -> bool:
    """No NaN or inf in a (a sum is non-finite iff an entry is, or the finite sum overflows,
    which is refused too): one C call instead of isfinite + all."""
    return math.isfinite(_sum(a, axis=None))


def _finite(*xs) -> bool:
    return all(np.isfinite(x).all() for x in xs)


class QpSafetyFilter:
    """x = [qdot; lam_dot] nearest to x_ref under the limits (see module docstring)."""

    def __init__(self, n_joints: int, limits: SafetyLimits | None = None, dt: float = 0.01,
                 weights: Sequence[float] | None = None, max_iter: int = 2000,
                 eps: float = 1e-8, osqp_settings: dict | None = None, daqp_settings: dict | None = None):
        self.n = int(n_joints)
        self.nx = self.n + 1
        self.limits = limits if limits is not None else SafetyLimits()
        self.dt = float(dt)
        L = self.limits
        for name in ("q_lower", "q_upper", "qdot_max"):
            if getattr(L, name).shape != (self.n,):
                raise ValueError(f"SafetyLimits.{name} has shape {getattr(L, name).shape}, need ({self.n},)")
        self._a_max = np.broadcast_to(np.asarray(L.qddot_max, dtype=float), (self.n,)).copy()
        # decelerations of the braking-aware bounds: joints up, joints down, lambda up, lambda down
        self._a_stop = np.concatenate([self._a_max, self._a_max, [L.lam_ddot_max, L.lam_ddot_max]])
        if np.any(~(self._a_stop > 0)) or not L.workspace_decel > 0:
            raise ValueError("qddot_max, lam_ddot_max and workspace_decel must be > 0 (inf allowed)")
        self._k_rcm = np.broadcast_to(np.asarray(L.k_rcm, dtype=float), (3,)).copy()
        self._ws_n = np.array([n for n, _ in L.planes]).reshape(-1, 3)
        self._ws_b = np.array([b for _, b in L.planes], dtype=float)
        self.n_ws = len(self._ws_b)
        # default cost weights W (diagonal); a call's `weights` overrides them for that call only
        self.default_weights = np.ones(self.nx) if weights is None else np.asarray(weights, dtype=float).copy()
        if self.default_weights.shape != (self.nx,) or np.any(~(self.default_weights > 0)):
            raise ValueError(f"weights must be {self.nx} positive numbers")
        self.weights = self.default_weights.copy()  # the weights of the current problem
        self._on_default = True                     # self.weights == default_weights

        # Row layout of A: [box (nx) | tip speed (3) | workspace (n_ws) | RCM equality (3)]
        n, nx = self.n, self.nx
        self._r_tip = nx
        self._r_ws = nx + 3
        self._r_rcm = nx + 3 + self.n_ws
        self.m = self._r_rcm + 3
        pattern = np.zeros((self.m, nx), dtype=bool)
        pattern[:nx, :nx] = np.eye(nx, dtype=bool)
        pattern[self._r_tip:self._r_rcm, :n] = True
        pattern[self._r_rcm:, :] = True
        # CSC order of the structural non-zeros: column-major, rows ascending.
        cols, rows = np.nonzero(pattern.T)
        self._A_rows, self._A_cols = rows, cols
        self._A_dense = np.zeros((self.m, nx))
        self._A_dense[:nx, :nx] = np.eye(nx)
        A_pat = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(self.m, nx))
        A_pat.sort_indices()
        assert A_pat.nnz == len(rows) and np.array_equal(A_pat.indices, rows)
        P = sp.csc_matrix(sp.diags(self.weights))  # upper triangle of a diagonal: itself
        self._l = np.full(self.m, -_INF)
        self._u = np.full(self.m, _INF)
        self._l[:nx], self._u[:nx] = -1.0, 1.0
        self._l[self._r_tip:self._r_ws], self._u[self._r_tip:self._r_ws] = -1.0, 1.0
        self._l[self._r_rcm:] = self._u[self._r_rcm:] = 0.0  # equality rows are typed at setup
        self._solver = osqp.OSQP()
        # adaptive_rho_interval fixed (not OSQP's setup-time-based default) so that runs
        # are reproducible, iteration for iteration, whatever the machine load.
        settings = dict(verbose=False, eps_abs=eps, eps_rel=eps, polishing=True, polish_refine_iter=5,
                        max_iter=max_iter, warm_starting=True, check_termination=5,
                        adaptive_rho_interval=50)
        settings.update(osqp_settings or {})
        self._solver.setup(P, np.zeros(nx), A_pat, self._l.copy(), self._u.copy(), **settings)
        self._ok_status = osqp.SolverStatus.OSQP_SOLVED
        self._refine_status = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                               osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
        # daqp: simple bounds are the first nx entries of (blower, bupper), A holds the other rows.
        # Set up on the first solve (it needs real data); a failed solve sets it up afresh.
        self.solver_name = self.limits.qp_solver
        self._osqp_weights = self.weights.copy()   # the weights loaded into OSQP
        self._daqp = daqp.Model()
        self._daqp_ready = False
        self._daqp_sense = np.zeros(self.m, dtype=np.int32)
        self._daqp_sense[self._r_rcm:] = _DAQP_EQUALITY
        self._daqp_settings = {"primal_tol": 1e-10, "iter_limit": 200, **(daqp_settings or {})}
        self._H = np.diag(self.weights)
        self._f = np.zeros(nx)
        # the inputs of `filter` and their shapes
        self._input_names = ("x_ref", "q", "qdot_prev", "J_rcm", "p_rcm", "p_trocar", "J_tip", "p_tip", "weights")
        self._shapes = ((nx,), (n,), (n,), (3, nx), (3,), (3,), (3, n), (3,), (nx,))
        self._adt = self._a_max * self.dt
        self._a_q2 = np.concatenate([self._a_max, self._a_max])
        self._vb = self.limits.v_tip_max / math.sqrt(3.0)
        self._l[self._r_tip:self._r_ws], self._u[self._r_tip:self._r_ws] = -self._vb, self._vb  # constant
        self._neg_w = -self.weights
        self._ws_cycle = None                 # this cycle's workspace bounds (the check reuses them)
        # The cycle's per-joint arithmetic runs on Python floats: with 7 joints one numpy call
        # (~0.5 us) costs as much as ten float operations, and a reduction (~1 us) more. These are
        # the constants of `_bounds` and `check_max` as lists (the same formulas as `brake`).
        self._qhm_l = (L.q_upper - L.q_margin).tolist()          # upper stop point, per joint
        self._qlm_l = (L.q_lower + L.q_margin).tolist()          # lower stop point
        self._vmax_l = L.qdot_max.tolist()
        self._adt_l = self._adt.tolist()
        self._a_l = self._a_max.tolist()
        # the distance from a stop point beyond which brake(d, a, dt) > qdot_max: the stopping
        # distance from qdot_max (dt v + v^2 / 2a at v = qdot_max), with a relative margin far
        # above rounding (1e-6), so that skipping brake() there gives the same bound
        v = L.qdot_max
        self._d_free_l = ((self.dt * v + v * v / (2.0 * self._a_max)) * (1.0 + 1e-6) + 1e-12).tolist()
        self._two_over_a_l = (2.0 / self._a_max).tolist()
        self._k_rcm_l = self._k_rcm.tolist()
        self._ws_l = [(nrm.tolist(), float(b)) for nrm, b in L.planes]
        # the box lives in the QP's own bound vectors (simple bounds are their first nx entries)
        self._lo = self._l[:nx]
        self._hi = self._u[:nx]
        self._ws_u = self._u[self._r_ws:self._r_rcm]

    # ------------------------------------------------------------------ bounds
    def _box(self, q, qdot_prev, lam):
        """Per-variable lower/upper bounds and their components (name -> (lo, hi))."""
        L, dt, n = self.limits, self.dt, self.n
        stop = brake(np.concatenate([L.q_upper - L.q_margin - q, q - L.q_lower - L.q_margin,
                                     [L.lam_max - lam, lam - L.lam_min]]), self._a_stop, dt)
        comp = {
            "qdot_max": (-L.qdot_max, L.qdot_max),
            "q_limits": (-stop[n:2 * n], stop[:n]),
            "accel": (qdot_prev - self._a_max * dt, qdot_prev + self._a_max * dt),
        }
        lam_comp = {
            "lam_dot_max": (-L.lam_dot_max, L.lam_dot_max),
            "lam_box": (-float(stop[-1]), float(stop[-2])),
        }
        lo = np.empty(n + 1)
        hi = np.empty(n + 1)
        lo[:n] = np.maximum(np.maximum(comp["qdot_max"][0], comp["q_limits"][0]), comp["accel"][0])
        hi[:n] = np.minimum(np.minimum(comp["qdot_max"][1], comp["q_limits"][1]), comp["accel"][1])
        lo[n] = max(-L.lam_dot_max, lam_comp["lam_box"][0])
        hi[n] = min(L.lam_dot_max, lam_comp["lam_box"][1])
        return lo, hi, comp, lam_comp

    def _bounds(self, q, qdot_prev, lam):
        """(lo, hi, whether lo > hi anywhere): the combined bounds of `_box`, without naming the
        components (that is only needed to explain an infeasible box or the active set). Python
        floats over the joints (the operations of `brake`, in its order), written into the QP's
        bound vectors: lo and hi are views of them."""
        dt = self.dt
        dt2 = dt * dt
        sqrt = math.sqrt
        lo_l, hi_l = [], []
        for qj, vj, hm, lm, a, vmax, adt, d_free in zip(
                q.tolist() if isinstance(q, np.ndarray) else q,
                qdot_prev.tolist() if isinstance(qdot_prev, np.ndarray) else qdot_prev,
                self._qhm_l, self._qlm_l, self._a_l, self._vmax_l, self._adt_l, self._d_free_l):
            # (conditional expressions: max/min as the builtins pick, at a fraction of a call.
            # Farther than d_free from a stop point, brake() exceeds vmax: vmax is the bound)
            d = hm - qj
            if d > d_free:
                hi = vmax
            else:
                d = d if d > 0.0 else 0.0
                up = 2.0 * d / (dt + sqrt(dt2 + 2.0 * d / a))
                hi = up if up < vmax else vmax
            d = qj - lm
            if d > d_free:
                lo = -vmax
            else:
                d = d if d > 0.0 else 0.0
                down = -(2.0 * d / (dt + sqrt(dt2 + 2.0 * d / a)))
                lo = down if down > -vmax else -vmax
            b = vj - adt
            lo_l.append(b if b > lo else lo)
            b = vj + adt
            hi_l.append(b if b < hi else hi)
        L = self.limits
        a = L.lam_ddot_max
        d = L.lam_max - lam
        d = d if d > 0.0 else 0.0
        up = 2.0 * d / (dt + sqrt(dt2 + 2.0 * d / a))
        d = lam - L.lam_min
        d = d if d > 0.0 else 0.0
        down = 2.0 * d / (dt + sqrt(dt2 + 2.0 * d / a))
        lo_l.append(max(-L.lam_dot_max, -down))
        hi_l.append(min(L.lam_dot_max, up))
        lo, hi = self._lo, self._hi
        lo[:] = lo_l
        hi[:] = hi_l
        self._lo_l, self._hi_l = lo_l, hi_l
        return lo, hi, any(map(float.__gt__, lo_l, hi_l))

    def _ws_upper_l(self, p_tip: list) -> list:
        """Upper bound of n . (J_tip qdot) per half-space (0 when already on the no-go side)."""
        dt, decel = self.dt, self.limits.workspace_decel
        out = []
        for (n0, n1, n2), b in self._ws_l:
            d = b - (n0 * p_tip[0] + n1 * p_tip[1] + n2 * p_tip[2])
            out.append(_brake1(d, decel, dt))
        return out

    # ------------------------------------------------------------------ check
    def check(self, x, q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, J_tip, p_tip) -> dict:
        """Violation (>= 0, in velocity units: rad/s, 1/s, m/s) of every constraint group at x.

        Computed from the limits and the state directly (not from the QP matrices), so
        it is an independent check of the solver's answer. (Written with few, whole-array
        numpy calls: it runs on every cycle's answer.)
        """
        L, dt, n = self.limits, self.dt, self.n
        x = np.asarray(x, dtype=float)
        qd, ld = x[:n], float(x[n])
        q = np.asarray(q, dtype=float)
        adt = self._adt
        v_tip = np.asarray(J_tip) @ qd
        d = np.concatenate((L.q_upper - L.q_margin - q, q - L.q_lower - L.q_margin))
        qb = brake(d, self._a_q2, dt)          # [upper stop speeds; lower stop speeds]
        lam_hi = _brake1(L.lam_max - lam, L.lam_ddot_max, dt)
        lam_lo = _brake1(lam - L.lam_min, L.lam_ddot_max, dt)
        mx = _max
        out = {
            "qdot_max": max(float(mx(np.abs(qd) - L.qdot_max)), 0.0),
            "q_limits": max(float(mx(qd - qb[:n])), float(mx(-qb[n:] - qd)), 0.0),
            "accel": max(float(mx(np.abs(qd - qdot_prev) - adt)), 0.0),
            "lam_dot_max": max(abs(ld) - L.lam_dot_max, 0.0),
            "lam_box": max(ld - lam_hi, -lam_lo - ld, 0.0),
            "tip_speed": max(float(mx(np.abs(v_tip))) - self._vb, 0.0),
            "workspace": 0.0,
        }
        if self.n_ws:  # (the half-spaces of L.planes, stacked at construction)
            ws_hi = brake(self._ws_b - self._ws_n @ np.asarray(p_tip), L.workspace_decel, dt)
            out["workspace"] = max(float(mx(self._ws_n @ v_tip - ws_hi)), 0.0)
        rhs = self._k_rcm * (np.asarray(p_trocar) - np.asarray(p_rcm))
        out["rcm"] = float(mx(np.abs(np.asarray(J_rcm) @ x - rhs)))
        return out

    # ------------------------------------------------------------------ hold
    def hold_command(self, q, qdot_prev) -> np.ndarray:
        """The fallback command (module docstring): stop, or decelerate as fast as allowed."""
        L, dt, n = self.limits, self.dt, self.n
        x = np.zeros(self.nx)
        try:
            qdot_prev = np.asarray(qdot_prev, dtype=float)
            q = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            return x
        if qdot_prev.shape != (n,) or not _finite(qdot_prev):
            return x
        a = self._a_max * dt
        h = np.clip(0.0, qdot_prev - a, qdot_prev + a)
        if q.shape == (n,) and _finite(q):
            h = np.clip(h, np.minimum((L.q_lower - q) / dt, 0.0), np.maximum((L.q_upper - q) / dt, 0.0))
        x[:n] = h
        return x

    def _hold(self, status, q, qdot_prev, state=None) -> FilterResult:
        x = self.hold_command(q, qdot_prev)
        viol = math.inf
        if state is not None:
            try:
                viol = max(self.check(x, *state).values())
            except (ValueError, TypeError):
                pass
        # A failed solve leaves a useless iterate behind: restart the next one cold.
        self._solver.warm_start(x=np.zeros(self.nx), y=np.zeros(self.m))
        self._daqp_ready = False
        return FilterResult(x=x, ok=False, status=status, max_violation=viol)

    def reset(self) -> None:
        """Forget the warm start of both solvers (after a warm-up pass, or a new task)."""
        self._solver.warm_start(x=np.zeros(self.nx), y=np.zeros(self.m))
        self._daqp_ready = False

    # ------------------------------------------------------------------ solve
    def filter(self, x_ref, q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, J_tip, p_tip,
               weights=None) -> FilterResult:
        """One cycle. All arrays in world/joint units; returns the filtered [qdot; lam_dot]."""
        n = self.n
        try:
            x_ref = np.asarray(x_ref, dtype=float)
            q = np.asarray(q, dtype=float)
            qdot_prev = np.asarray(qdot_prev, dtype=float)
            lam = float(lam)
            J_rcm = np.asarray(J_rcm, dtype=float)
            p_rcm = np.asarray(p_rcm, dtype=float)
            p_trocar = np.asarray(p_trocar, dtype=float)
            J_tip = np.asarray(J_tip, dtype=float)
            p_tip = np.asarray(p_tip, dtype=float)
            w = self.default_weights if weights is None else np.asarray(weights, dtype=float)
        except (TypeError, ValueError) as e:
            return self._hold(f"invalid input: {e}", q, qdot_prev)
        arrays = (x_ref, q, qdot_prev, J_rcm, p_rcm, p_trocar, J_tip, p_tip, w)
        if tuple(a.shape for a in arrays) != self._shapes:   # one comparison; the loop names the culprit
            for name, arr, shape in zip(self._input_names, arrays, self._shapes):
                if arr.shape != shape:
                    return self._hold(f"invalid input: {name} has shape {arr.shape}, need {shape}", q, qdot_prev)
        # Finiteness: one sum over the inputs (NaN or inf in any entry makes it non-finite; a
        # finite overflow is refused too); only a failure names the culprit. Python sums of the
        # entries (a numpy reduction costs ~1 us each); the lists serve the bounds and the check.
        ql, qpl = q.tolist(), qdot_prev.tolist()
        prl, ptl, ptipl = p_rcm.tolist(), p_trocar.tolist(), p_tip.tolist()
        if not (math.isfinite(lam) and math.isfinite(sum(x_ref.tolist()) + sum(ql) + sum(qpl)
                                                     + sum(J_rcm.ravel().tolist()) + sum(prl) + sum(ptl)
                                                     + sum(J_tip.ravel().tolist()) + sum(ptipl)
                                                     + sum(w.tolist()))):
            bad = next((nm for nm, arr in zip(self._input_names, arrays) if not _all_finite(arr)), "lam")
            return self._hold(f"invalid input: {bad} is not finite", q, qdot_prev)
        if w is not self.default_weights and (w <= 0).any():
            return self._hold("invalid input: weights must be > 0", q, qdot_prev)
        state = (q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, J_tip, p_tip)

        e0, e1, e2 = ptl[0] - prl[0], ptl[1] - prl[1], ptl[2] - prl[2]    # p_trocar - p_rcm
        rcm_norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if rcm_norm > self.limits.rcm_tolerance:
            return self._hold(f"RCM error {1e3 * rcm_norm:.2f} mm above tolerance "
                              f"{1e3 * self.limits.rcm_tolerance:.2f} mm", q, qdot_prev, state)

        lo, hi, conflict = self._bounds(ql, qpl, lam)
        if conflict:
            gap = lo - hi
            bad = np.nonzero(gap > 1e-12)[0]
            if bad.size:
                _, _, comp, lam_comp = self._box(q, qdot_prev, lam)
                j = int(bad[0])
                if j < n:
                    lo_name = max(comp, key=lambda k: comp[k][0][j])
                    hi_name = min(comp, key=lambda k: comp[k][1][j])
                else:
                    lo_name = max(lam_comp, key=lambda k: lam_comp[k][0])
                    hi_name = min(lam_comp, key=lambda k: lam_comp[k][1])
                return self._hold(f"infeasible: {lo_name} and {hi_name} bounds conflict on variable {j}",
                                  q, qdot_prev, state)
            tie = gap > 0  # round-off only (<= 1e-12): make the box a point
            mid = 0.5 * (lo + hi)
            lo[tie] = mid[tie]
            hi[tie] = mid[tie]
            self._lo_l, self._hi_l = lo.tolist(), hi.tolist()

        # ---- fill the QP (the box is already in l[:nx], u[:nx]: lo and hi are views of them)
        A = self._A_dense
        A[self._r_tip:self._r_ws, :n] = J_tip
        if self.n_ws:
            A[self._r_ws:self._r_rcm, :n] = self._ws_n.dot(J_tip)
        A[self._r_rcm:, :] = J_rcm
        l, u = self._l, self._u
        ws_upper = self._ws_cycle = self._ws_upper_l(ptipl) if self.n_ws else None
        if self.n_ws:
            self._ws_u[:] = ws_upper
        kr = self._k_rcm_l
        l[self._r_rcm:] = u[self._r_rcm:] = rhs = [kr[0] * e0, kr[1] * e1, kr[2] * e2]
        self._cycle = (ql, qpl, lam, J_rcm, prl, ptl, J_tip, rhs)
        if weights is None:
            weights_changed = not self._on_default
        else:
            weights_changed = not np.array_equal(w, self.weights)
        if weights_changed:
            self.weights = w.copy()
            self._neg_w = -self.weights
        self._on_default = weights is None or (self._on_default and not weights_changed)
        np.multiply(self._neg_w, x_ref, out=self._f)          # f = -W x_ref

        x, how, iters, solver, fail, max_v = None, "", 0, self.solver_name, "", None
        if self.solver_name == "daqp":
            x, iters, fail = self._solve_daqp(weights_changed)
            if x is not None:
                # daqp applies the simple bounds in its factored space, so an active bound comes
                # back off by rounding (0.02 + 2e-17); put it exactly on the box, as OSQP's polish
                # does (a joint at its acceleration bound must read as stoppable in one cycle).
                np.maximum(x, lo, out=x)
                np.minimum(x, hi, out=x)
                max_v, tol, worst = self._checked(x, state)
                if max_v > tol:  # not trusted: solved again below (the check decides)
                    x, max_v, fail = None, None, f"check failed on {worst} by {max_v:.3g}"
            if x is None and fail != "infeasible":
                # a numerical failure of the active set: the same problem again with OSQP
                solver = "osqp"
                x, how, iters, fail2 = self._solve_osqp(x_ref)
                how = f" (daqp {fail}; OSQP fallback{how})"
                fail = fail2
            elif x is None:
                fail = "QP infeasible (daqp)"
        else:
            x, how, iters, fail = self._solve_osqp(x_ref)
        if x is None:
            return self._hold(fail, q, qdot_prev, state)
        if max_v is None:
            if not _finite(x):
                return self._hold("QP returned a non-finite solution", q, qdot_prev, state)
            max_v, tol, worst = self._checked(x, state)
            if max_v > tol:
                return self._hold(f"check failed: {worst} violated by {max_v:.3g} (tol {tol:.3g})",
                                  q, qdot_prev, state)
        # what `active` needs, as of this cycle (the lists are this cycle's own objects)
        lo_c, hi_c, J_tip_c = self._lo_l, self._hi_l, J_tip.copy()

        def active():
            _, _, comp, lam_comp = self._box(np.array(ql), np.array(qpl), lam)
            return self._active(x, np.array(lo_c), np.array(hi_c), comp, lam_comp, J_tip_c, ws_upper)

        return FilterResult(x=x, ok=True, status="solved" + how, max_violation=max_v,
                            iterations=iters, solver=solver, _active_fn=active)

    def _solve_daqp(self, weights_changed: bool):
        """(x, iterations, failure): x None on failure ("infeasible" or daqp's exit flag)."""
        d, nx = self._daqp, self.nx
        A_rows = self._A_dense[nx:]
        if weights_changed or not self._daqp_ready:
            np.fill_diagonal(self._H, self.weights)
        if not self._daqp_ready:
            d.setup(self._H, self._f, A_rows, self._u, self._l, self._daqp_sense)
            d.settings = self._daqp_settings
            self._daqp_ready = True
        elif weights_changed:
            d.update(H=self._H, f=self._f, A=A_rows, bupper=self._u, blower=self._l)
        else:
            d.update(f=self._f, A=A_rows, bupper=self._u, blower=self._l)
        x, _fval, flag, info = d.solve()
        iters = int(info["iterations"])
        if flag == 1:
            return np.array(x, dtype=float), iters, ""
        self._daqp_ready = False  # start the next solve from a fresh working set
        return None, iters, "infeasible" if flag == -1 else f"exit flag {flag}"

    def _checked(self, x, state) -> tuple[float, float, str]:
        """(largest violation per `check`, its tolerance, the worst group); inf for a non-finite x.
        The cycle's path computes the largest violation only (`check_max`, the same formulas, on
        the cycle's state as floats); the groups are named (`check`) only when it is above the
        tolerance."""
        xl = x.tolist()
        if not math.isfinite(sum(xl)):
            return math.inf, 0.0, "non-finite solution"
        tol = self.limits.check_tolerance * (1.0 + max(map(abs, xl)))
        ql, qpl, lam, J_rcm, prl, ptl, J_tip, rhs = self._cycle
        v = self._check_max(x, xl, ql, qpl, lam, J_rcm, rhs, J_tip, self._ws_cycle)
        if v <= tol:
            return v, tol, ""
        viol = self.check(x, *state)
        worst = max(viol, key=viol.get)
        return viol[worst], tol, worst

    def check_max(self, x, q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, J_tip, p_tip, ws_upper=None) -> float:
        """max(check(...).values()) with far fewer numpy calls (Python floats over the joints):
        the same constraints, computed from the limits and the state, not the QP."""
        x = np.asarray(x, dtype=float)
        f = lambda a: np.asarray(a, dtype=float).tolist()   # noqa: E731
        if ws_upper is None and self.n_ws:
            ws_upper = self._ws_upper_l(f(p_tip))
        kr, ptl, prl = self._k_rcm_l, f(p_trocar), f(p_rcm)
        rhs = [kr[k] * (ptl[k] - prl[k]) for k in range(3)]
        return self._check_max(x, x.tolist(), f(q), f(qdot_prev), float(lam), np.asarray(J_rcm, dtype=float), rhs,
                               np.asarray(J_tip, dtype=float), ws_upper)

    def _check_max(self, x, xl, ql, qpl, lam, J_rcm, rcm_rhs, J_tip, ws_upper) -> float:
        L, dt, n = self.limits, self.dt, self.n
        dt2 = dt * dt
        sqrt = math.sqrt
        m = 0.0
        for qd, qj, vj, hm, lm, two_a, vmax, adt in zip(xl, ql, qpl, self._qhm_l, self._qlm_l,
                                                        self._two_over_a_l, self._vmax_l, self._adt_l):
            d = hm - qj
            d = d if d > 0.0 else 0.0
            up = d / (sqrt(d * two_a + dt2) + dt) * 2.0          # brake(d, a, dt)
            d = qj - lm
            d = d if d > 0.0 else 0.0
            down = d / (sqrt(d * two_a + dt2) + dt) * 2.0
            b = down if down < vmax else vmax                    # -(the lower bound)
            a = adt - vj
            v = -(qd + (a if a < b else b))                      # below the lower bound
            if v > m:
                m = v
            b = up if up < vmax else vmax                        # the upper bound
            a = vj + adt
            v = qd - (a if a < b else b)                         # above it
            if v > m:
                m = v
        ld = xl[n]
        lam_hi = _brake1(L.lam_max - lam, L.lam_ddot_max, dt)
        lam_lo = _brake1(lam - L.lam_min, L.lam_ddot_max, dt)
        m = max(m, abs(ld) - L.lam_dot_max, ld - lam_hi, -lam_lo - ld)
        t0, t1, t2 = J_tip.dot(x[:n]).tolist()
        m = max(m, max(abs(t0), abs(t1), abs(t2)) - self._vb)
        if self.n_ws:
            for ((n0, n1, n2), _), wu in zip(self._ws_l, ws_upper):
                m = max(m, n0 * t0 + n1 * t1 + n2 * t2 - wu)
        r0, r1, r2 = J_rcm.dot(x).tolist()
        return max(m, abs(r0 - rcm_rhs[0]), abs(r1 - rcm_rhs[1]), abs(r2 - rcm_rhs[2]))

    def _solve_osqp(self, x_ref):
        """(x, note, iterations, failure) from OSQP, with the KKT polish when ADMM stops short."""
        s = self._solver
        if not np.array_equal(self._osqp_weights, self.weights):
            self._osqp_weights = self.weights.copy()
            s.update(Px=self.weights)
        s.update(q=self._f, l=self._l, u=self._u, Ax=self._A_dense[self._A_rows, self._A_cols])
        res = s.solve(raise_error=False)
        info = res.info
        status = info.status_val
        x, how = None, ""
        if status == self._ok_status and info.status_polish == 1:
            x = np.array(res.x)
        elif res.x is not None and res.y is not None and status in self._refine_status:
            # ADMM stopped short (max_iter on a degenerate problem) or OSQP's polish
            # failed: polish from its iterate ourselves, accepted only with a KKT certificate.
            polished = self._kkt_polish(x_ref, np.array(res.x), np.array(res.y))
            if polished is not None:
                x, y = polished
                s.warm_start(x=x, y=y)  # the next cycle starts from the exact optimum
                how = " (KKT-polished)"
            elif status == self._ok_status:
                x = np.array(res.x)  # converged to eps without a polished active set
        return x, how, int(info.iter), "" if x is not None else f"QP {info.status}"

    def _kkt_polish(self, x_ref, x0, y0, max_rounds: int = 12):
        """Active-set refinement from an approximate primal-dual pair: (x, y), or None
        unless certified.

        Primal-dual active-set steps (the rule OSQP's own polish uses for its guess):
        a row is taken as upper-active when y + (A x - u) > 0, lower-active when
        -y + (l - A x) > 0; the equality-constrained QP on that set is solved exactly,
        and the step repeats from the new (x, y). Rows enter by decreasing score and
        only when linearly independent of those already in (degenerate vertices
        have more candidate rows than variables). The result is returned only when
        the KKT conditions hold: primal feasible, multipliers of the right sign;
        stationarity and complementarity hold by construction. For this strictly
        convex QP that is THE optimum.
        """
        A, l, u, w = self._A_dense, self._l, self._u, self.weights
        nx = self.nx
        eq = (u - l) <= 0.0
        x, y = x0, y0
        for _ in range(max_rounds):
            z = A @ x
            s_up = np.where(eq, np.inf, y + (z - u))
            s_lo = np.where(eq, -np.inf, -y + (l - z))
            score = np.maximum(s_up, s_lo)
            upper_pick = s_up >= s_lo
            S, lower_rows = [], []
            Q = np.zeros((nx, nx))  # orthonormal basis of the rows taken so far (Gram-Schmidt)
            for i in np.argsort(-score):
                k = len(S)
                if score[i] <= 0.0 or k == nx:
                    break
                a = A[i]
                r = a - Q[:k].T @ (Q[:k] @ a)
                r = r - Q[:k].T @ (Q[:k] @ r)  # second pass for orthogonality
                nr = float(np.linalg.norm(r))
                if nr > 1e-9 * float(np.linalg.norm(a)):
                    Q[k] = r / nr
                    S.append(i)
                    lower_rows.append(not eq[i] and not upper_pick[i])
            if not eq[np.array(S, dtype=int)].sum() == eq.sum():
                return None  # the equality rows themselves are dependent
            S = np.array(S, dtype=int)
            lower_S = np.array(lower_rows, dtype=bool)
            A_S = A[S]
            b_S = np.where(lower_S, l[S], u[S])
            # Null-space solution of the equality-constrained QP: x = x_p + Z v with
            # A_S x_p = b_S, A_S Z = 0 (rows independent by construction). Unlike the
            # Schur complement, the error in x then scales with |x|, not |x_ref|.
            U, sv, Vt = np.linalg.svd(A_S)
            k = len(S)
            x = Vt[:k].T @ ((U.T @ b_S) / sv)
            Z = Vt[k:].T
            if Z.shape[1]:
                ZW = Z.T * w
                x = x + Z @ np.linalg.solve(ZW @ Z, ZW @ (x_ref - x))
            nu = U @ ((Vt[:k] @ (w * (x_ref - x))) / sv)  # A_S^T nu = W (x_ref - x)
            y = np.zeros(self.m)
            y[S] = nu
            dtol = 1e-10 * (1.0 + float(np.max(np.abs(nu), initial=0.0)))
            ineq_S = ~eq[S]
            wrong_sign = np.any(ineq_S & lower_S & (nu > dtol)) or np.any(ineq_S & ~lower_S & (nu < -dtol))
            Ax = A @ x
            ptol = 1e-9 * (1.0 + float(np.max(np.abs(x))))
            infeasible = np.any(Ax - u > ptol) or np.any(l - Ax > ptol)
            if not (wrong_sign or infeasible):
                return x, y
        return None

    def _active(self, x, lo, hi, comp, lam_comp, J_tip, ws_upper) -> list:
        """Names of the inequality constraints at their bound (tolerance 1e-7 relative)."""
        n, names = self.n, []
        tol = 1e-7

        def at(val, bound):
            return np.abs(val - bound) <= tol * (1.0 + np.abs(bound))

        hit_lo, hit_hi = at(x, lo), at(x, hi)
        for j in np.flatnonzero(hit_lo | hit_hi):  # which component set the combined bound
            parts = comp if j < n else lam_comp
            for name, (cl, ch) in parts.items():
                cl_j, ch_j = (cl[j], ch[j]) if j < n else (cl, ch)
                if (hit_lo[j] and at(cl_j, lo[j])) or (hit_hi[j] and at(ch_j, hi[j])):
                    names.append(f"{name}[{j}]" if j < n else name)
        v_tip = J_tip @ x[:n]
        vb = self.limits.v_tip_max / math.sqrt(3.0)
        names.extend(f"tip_speed[{'xyz'[k]}]" for k in np.flatnonzero(at(np.abs(v_tip), vb)))
        if self.n_ws:
            names.extend(f"workspace[{k}]" for k in np.flatnonzero(at(self._ws_n @ v_tip, ws_upper)))
        return names
