"""QP safety filter: every command satisfies every limit, and it is THE optimum.

The reference problem and the constraint check are written here from the limit
definitions (safety_filter.py's module docstring), independently of the filter's
own matrices and of its `check`, and solved with daqp through qpsolvers.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
import yaml

from lapcam_nodes.core.ibvs import IbvsRcmLaw, rcm_jacobian, rcm_point
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.safety_filter import FilterResult, QpSafetyFilter, SafetyLimits

ROOT = Path(__file__).resolve().parents[1]
ROBOT = yaml.safe_load((ROOT / "config" / "robot.yaml").read_text())["/**"]["ros__parameters"]
CAM = yaml.safe_load((ROOT / "config" / "camera.yaml").read_text())["/**"]["ros__parameters"]
Q_HOME = np.array(ROBOT["initial_joint_positions"], dtype=float)
TROCAR = np.array(ROBOT["trocar_xyz"], dtype=float)
LAM0 = float(ROBOT["lambda_initial"])
DT = 0.01
N = 7


@pytest.fixture(scope="module")
def kin() -> ScopeKinematics:
    return ScopeKinematics(ROOT / ROBOT["urdf_path"], ROBOT["joint_names"])


def tissue_plane(z: float = -0.085):
    """Allowed side z >= z_plane, as n . p <= b with n = -e_z."""
    return (np.array([0.0, 0.0, -1.0]), -z)


# ---------------------------------------------------------------- independent reference
def stop_speed(d, a):
    """Fastest speed v with dt v + v^2 / (2 a) <= max(d, 0): one step at v, then brake at a."""
    d = np.maximum(d, 0.0)
    return np.sqrt((a * DT) ** 2 + 2.0 * a * d) - a * DT


def reference_bounds(lim: SafetyLimits, q, qdot_prev, lam):
    a = np.broadcast_to(np.asarray(lim.qddot_max, float), (N,))
    lb = np.max([-lim.qdot_max,
                 -stop_speed(q - lim.q_lower - lim.q_margin, a),
                 qdot_prev - a * DT], axis=0)
    ub = np.min([lim.qdot_max,
                 stop_speed(lim.q_upper - lim.q_margin - q, a),
                 qdot_prev + a * DT], axis=0)
    lb_l = max(-lim.lam_dot_max, -stop_speed(lam - lim.lam_min, lim.lam_ddot_max))
    ub_l = min(lim.lam_dot_max, stop_speed(lim.lam_max - lam, lim.lam_ddot_max))
    return np.r_[lb, lb_l], np.r_[ub, ub_l]


def reference_solve(lim: SafetyLimits, x_ref, w, q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, J_tip, p_tip):
    """daqp on the same problem, built from the limit definitions. None if infeasible."""
    lb, ub = reference_bounds(lim, q, qdot_prev, lam)
    if np.any(lb > ub + 1e-12):
        return None
    ub = np.maximum(ub, lb)
    vb = lim.v_tip_max / math.sqrt(3.0)
    G = [np.c_[J_tip, np.zeros(3)], np.c_[-J_tip, np.zeros(3)]]
    h = [np.full(3, vb), np.full(3, vb)]
    for nrm, b in lim.planes:  # approach speed toward the half-space that can still stop
        G.append(np.r_[nrm @ J_tip, 0.0][None, :])
        h.append(np.array([stop_speed(b - nrm @ p_tip, lim.workspace_decel)]))
    k = np.broadcast_to(np.asarray(lim.k_rcm, float), (3,))
    return qpsolvers.solve_qp(np.diag(w), -w * x_ref, np.vstack(G), np.concatenate(h),
                              J_rcm, k * (p_trocar - p_rcm), lb, ub, solver="daqp",
                              primal_tol=1e-10)


def violations(lim: SafetyLimits, x, q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, J_tip, p_tip) -> dict:
    """Each constraint evaluated on the motion it produces (velocity units)."""
    qd, ld = x[:N], x[N]
    a = np.broadcast_to(np.asarray(lim.qddot_max, float), (N,))
    v_tip = J_tip @ qd
    # one step ahead (implied by the braking bounds; "no deeper" when already past a limit)
    q1 = q + DT * qd
    lam1 = lam + DT * ld
    out = {
        "velocity": np.max(np.abs(qd) - lim.qdot_max),
        "position_braking": max(np.max(qd - stop_speed(lim.q_upper - lim.q_margin - q, a)),
                                np.max(-stop_speed(q - lim.q_lower - lim.q_margin, a) - qd)),
        "position_step": max(np.max(np.minimum(lim.q_lower + lim.q_margin, q) - q1),
                             np.max(q1 - np.maximum(lim.q_upper - lim.q_margin, q))) / DT,
        "accel": np.max(np.abs(qd - qdot_prev) - a * DT),
        "lam_dot": abs(ld) - lim.lam_dot_max,
        "lam_braking": max(ld - stop_speed(lim.lam_max - lam, lim.lam_ddot_max),
                           -stop_speed(lam - lim.lam_min, lim.lam_ddot_max) - ld),
        "lam_step": max(min(lim.lam_min, lam) - lam1, lam1 - max(lim.lam_max, lam)) / DT,
        "tip_axis": np.max(np.abs(v_tip)) - lim.v_tip_max / math.sqrt(3),
        "tip_norm": np.linalg.norm(v_tip) - lim.v_tip_max,
        "rcm": np.max(np.abs(J_rcm @ x - np.broadcast_to(np.asarray(lim.k_rcm, float), (3,)) * (p_trocar - p_rcm))),
    }
    for i, (nrm, b) in enumerate(lim.planes):
        out[f"ws{i}_braking"] = nrm @ v_tip - stop_speed(b - nrm @ p_tip, lim.workspace_decel)
        out[f"ws{i}_step"] = (nrm @ (p_tip + DT * v_tip) - max(b, nrm @ p_tip)) / DT
    return {k: max(float(v), 0.0) for k, v in out.items()}


def assert_hold_is_least_deceleration(lim, x, q, qdot_prev):
    """The hold never speeds a joint up or reverses it, and it exceeds the acceleration
    bound only to stop a joint at its hard limit."""
    a = np.broadcast_to(np.asarray(lim.qddot_max, float), (N,)) * DT
    qd = x[:N]
    assert x[N] == 0.0
    assert np.all(np.abs(qd) <= np.abs(qdot_prev)) and np.all(qd * qdot_prev >= 0)
    for j in range(N):
        if abs(qd[j] - qdot_prev[j]) > a[j] + 1e-12:
            at_limit = (np.isclose(q[j] + DT * qd[j], lim.q_upper[j]) or np.isclose(q[j] + DT * qd[j], lim.q_lower[j])
                        or (qd[j] == 0 and not lim.q_lower[j] < q[j] < lim.q_upper[j]))
            assert at_limit, (j, qd[j], qdot_prev[j], q[j])


def random_problem(rng, kin, lim):
    """q near home, lambda and RCM error near nominal, a previous command mostly RCM-consistent."""
    q = Q_HOME + rng.normal(0, 0.08, N)
    if rng.random() < 0.15:  # a joint near / inside its margin
        j = rng.integers(N)
        q[j] = (lim.q_upper[j] if rng.random() < 0.5 else lim.q_lower[j]) - np.sign(rng.normal()) * rng.uniform(0, 0.08)
    kin.update(q)
    lam = float(np.clip(rng.normal(LAM0, 0.15), 0.1, 0.97))
    p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
    p_trocar = p_rcm + rng.normal(0, 0.0005, 3)
    J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
    null = np.eye(N + 1) - np.linalg.pinv(J_rcm) @ J_rcm
    qdot_prev = (null @ rng.normal(0, 0.06, N + 1))[:N]
    if rng.random() < 0.1:
        qdot_prev = rng.normal(0, 0.3, N)  # arbitrary (often infeasible with the RCM equality)
    scale = 10.0 ** rng.uniform(-9, 6)
    x_ref = rng.normal(0, 1, N + 1) * scale
    w = np.ones(N + 1) if rng.random() < 0.5 else 10.0 ** rng.uniform(-1, 1, N + 1)
    return x_ref, w, (q, qdot_prev, lam, J_rcm, p_rcm, p_trocar, kin.J_tip.copy(), kin.p_tip.copy())


# ---------------------------------------------------------------- tests
def test_default_limits_come_from_the_urdf(kin):
    lim = SafetyLimits()
    np.testing.assert_allclose(lim.q_lower, kin.lower)
    np.testing.assert_allclose(lim.q_upper, kin.upper)
    # the stop-time cap applies however the limits are built: qddot_max x stop_time_s
    np.testing.assert_allclose(lim.qdot_max, np.minimum(0.5 * kin.velocity, 2.0 * 0.08))
    assert lim.v_tip_max == 0.05 and (lim.lam_min, lim.lam_max) == (0.2, 0.9)
    np.testing.assert_allclose(SafetyLimits(stop_time_s=0.0).qdot_max, 0.5 * kin.velocity)
    lim2 = SafetyLimits.from_kinematics(kin, velocity_scale=0.3, stop_time_s=0.0)
    np.testing.assert_allclose(lim2.qdot_max, 0.3 * kin.velocity)
    lim3 = SafetyLimits.from_kinematics(kin, velocity_scale=0.3)
    np.testing.assert_allclose(lim3.qdot_max, np.minimum(0.3 * kin.velocity, 0.16))


@pytest.mark.timeout(240)
@pytest.mark.parametrize("backend", ["daqp", "osqp"])
@pytest.mark.parametrize("config", ["default", "tight"])
def test_random_problems_satisfy_limits_and_match_daqp(kin, config, backend):
    """Both backends of the filter against the reference built here (daqp through qpsolvers on
    matrices written from the limit definitions, not the filter's)."""
    rng = np.random.default_rng({"default": 10, "tight": 11}[config])
    if config == "default":
        lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()], qp_solver=backend)
    else:  # tight limits, several half-spaces, one close to the tip so that it binds
        kin.update(Q_HOME)
        side = (np.array([1.0, 0.3, 0.0]), float(np.array([1.0, 0.3, 0.0]) @ kin.p_tip) + 0.0005)
        lim = SafetyLimits.from_kinematics(kin, velocity_scale=0.2, qddot_max=5.0, v_tip_max=0.02,
                                           lam_dot_max=0.05, q_margin=0.1,
                                           workspace=[tissue_plane(-0.01), side], qp_solver=backend)
    filt = QpSafetyFilter(N, lim, DT)
    counts = {"ok": 0, "infeasible": 0, "spurious_hold": 0, "kkt_polished": 0, "fallback": 0}
    for trial in range(300):
        x_ref, w, state = random_problem(rng, kin, lim)
        res = filt.filter(x_ref, *state, weights=w)
        assert isinstance(res, FilterResult) and res.x.shape == (N + 1,)
        ref = reference_solve(lim, x_ref, w, *state)
        if res.ok:
            v = violations(lim, res.x, *state)
            tol = 1e-6 * (1 + np.max(np.abs(res.x)))
            assert max(v.values()) <= tol, (trial, v)
            assert ref is not None, f"trial {trial}: filter solved a problem daqp calls infeasible"
            assert np.max(np.abs(res.x - ref)) < 1e-6, (trial, res.x - ref, res.active)
            counts["ok"] += 1
            counts["kkt_polished"] += "KKT" in res.status
            counts["fallback"] += "fallback" in res.status
            assert res.solver == backend or "OSQP fallback" in res.status, res.status
        else:
            # A hold is always safe; it must be the documented hold command.
            np.testing.assert_array_equal(res.x, filt.hold_command(state[0], state[1]))
            assert_hold_is_least_deceleration(lim, res.x, state[0], state[1])
            if ref is None:
                counts["infeasible"] += 1
            else:  # solvable, but OSQP (+ KKT polish) did not converge within max_iter
                counts["spurious_hold"] += 1
    print(config, counts)
    assert counts["ok"] >= 200, counts
    assert counts["infeasible"] >= 1, counts  # the infeasible branch was exercised too
    # Adversarial problems (arbitrary previous command, tight limits, 1e-9..1e6 references)
    # may defeat ADMM; the filter then holds. Allow at most 1 % of such spurious holds.
    assert counts["spurious_hold"] <= 3, counts


def _camera_K() -> np.ndarray:
    f0 = (CAM["height"] / 2.0) / math.tan(math.radians(CAM["vertical_fov_deg"]) / 2.0)
    return np.array([[f0, 0, CAM["width"] / 2.0], [0, f0, CAM["height"] / 2.0], [0, 0, 1.0]])


@pytest.mark.timeout(180)
@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_law_sequence_never_holds_spuriously_and_matches_daqp(kin, backend):
    """Cycle to cycle with the real law (qdot_prev = last output, a target that jumps
    every 1.5 s so that the limits bind, lambda_d stepping): every cycle is solved
    and equals daqp."""
    rng = np.random.default_rng(13)
    K = _camera_K()
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()], qp_solver=backend)
    filt = QpSafetyFilter(N, lim, DT)
    law = IbvsRcmLaw()
    q, lam, qd = Q_HOME.copy(), LAM0, np.zeros(N)
    f_d = np.array([CAM["width"] / 2.0, CAM["height"] / 2.0])
    active_seen, P = set(), None
    for k in range(1500):
        kin.update(q)
        if k % 150 == 0:  # new target somewhere in view, 60-100 mm in front of the lens
            z = rng.uniform(0.06, 0.1)
            P = kin.T_cam[:3, :3] @ np.array([rng.uniform(-0.4, 0.4) * z, rng.uniform(-0.3, 0.3) * z, z]) \
                + kin.T_cam[:3, 3]
            lam_d = rng.uniform(0.45, 0.65)
        Pc = kin.T_cam[:3, :3].T @ (P - kin.T_cam[:3, 3])
        f = K[:2, :2] @ (Pc[:2] / Pc[2]) + K[:2, 2]
        out = law.compute(kin, K, f, f_d, 0.08, lam, lam_d, TROCAR)
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
        p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
        state = (q, qd, lam, J_rcm, p_rcm, TROCAR, kin.J_tip.copy(), kin.p_tip.copy())
        x_ref = np.r_[out.qdot, out.lam_dot]
        res = filt.filter(x_ref, *state)
        ref = reference_solve(lim, x_ref, np.ones(N + 1), *state)
        assert ref is not None and res.ok, (k, res.status)
        assert np.max(np.abs(res.x - ref)) < 1e-6, k
        assert max(violations(lim, res.x, *state).values()) < 1e-6
        active_seen.update(a.split("[")[0] for a in res.active)
        qd = res.x[:N]
        q = q + DT * qd
        lam = lam + DT * res.x[N]
    assert {"tip_speed", "accel"} <= active_seen, active_seen  # the limits did bind


@pytest.mark.timeout(60)
def test_daqp_failure_falls_back_to_osqp_with_the_same_answer(kin):
    """A daqp run cut short (iteration limit 1) is solved again by OSQP, not held; the answer is
    the reference optimum. An unknown solver name is refused at construction."""
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()])
    cut = QpSafetyFilter(N, lim, DT, daqp_settings={"iter_limit": 1})
    rng = np.random.default_rng(21)
    fell_back = 0
    for _ in range(40):
        x_ref, w, state = random_problem(rng, kin, lim)
        res = cut.filter(x_ref, *state, weights=w)
        ref = reference_solve(lim, x_ref, w, *state)
        if res.ok and "OSQP fallback" in res.status:
            fell_back += 1
            assert res.solver == "osqp"
            assert np.max(np.abs(res.x - ref)) < 1e-6
    assert fell_back >= 5
    with pytest.raises(ValueError, match="qp_solver"):
        SafetyLimits.from_kinematics(kin, qp_solver="cvxpy")


@pytest.mark.timeout(60)
def test_filter_check_agrees_with_independent_check(kin):
    rng = np.random.default_rng(12)
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()])
    filt = QpSafetyFilter(N, lim, DT)
    for _ in range(50):
        x_ref, w, state = random_problem(rng, kin, lim)
        x = rng.normal(0, 0.3, N + 1)
        mine = violations(lim, x, *state)
        theirs = filt.check(x, *state)
        assert (max(mine.values()) > 1e-9) == (max(theirs.values()) > 1e-9)
        assert abs(mine["rcm"] - theirs["rcm"]) < 1e-12
        assert abs(mine["accel"] - theirs["accel"]) < 1e-12
        assert abs(mine["position_braking"] - theirs["q_limits"]) < 1e-9


def _home_state(kin, lam=LAM0, qdot_prev=None):
    kin.update(Q_HOME)
    J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
    p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
    qp = np.zeros(N) if qdot_prev is None else qdot_prev
    return dict(q=Q_HOME.copy(), qdot_prev=qp, lam=lam, J_rcm=J_rcm, p_rcm=p_rcm, p_trocar=p_rcm.copy(),
                J_tip=kin.J_tip.copy(), p_tip=kin.p_tip.copy())


@pytest.mark.parametrize("field", ["x_ref", "q", "qdot_prev", "J_rcm", "p_trocar", "J_tip", "p_tip", "lam"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_inputs_hold(kin, field, bad):
    filt = QpSafetyFilter(N, SafetyLimits.from_kinematics(kin), DT)
    st = _home_state(kin)
    x_ref = np.full(N + 1, 0.01)
    if field == "x_ref":
        x_ref[2] = bad
    elif field == "lam":
        st["lam"] = bad
    else:
        st[field] = np.array(st[field], dtype=float)
        st[field].flat[1] = bad
    res = filt.filter(x_ref, **st)
    assert not res.ok and "not finite" in res.status
    assert np.all(res.x == 0.0)  # at rest before, so the hold is a plain stop


def test_wrong_shapes_hold(kin):
    filt = QpSafetyFilter(N, SafetyLimits.from_kinematics(kin), DT)
    st = _home_state(kin)
    res = filt.filter(np.zeros(N), **st)
    assert not res.ok and "shape" in res.status and np.all(res.x == 0)


def test_hold_when_zero_is_unreachable_decelerates_within_the_acceleration_bound(kin):
    lim = SafetyLimits.from_kinematics(kin, qddot_max=2.0)
    filt = QpSafetyFilter(N, lim, DT)
    qdot_prev = np.array([1.5, -1.5, 0.01, 0.0, 3.0, -0.005, 0.5])  # above the velocity limits: infeasible
    st = _home_state(kin, qdot_prev=qdot_prev)
    res = filt.filter(np.zeros(N + 1), **st)
    assert not res.ok and "infeasible" in res.status
    a = 2.0 * DT
    expected = np.sign(qdot_prev) * np.maximum(np.abs(qdot_prev) - a, 0.0)
    np.testing.assert_allclose(res.x[:N], expected, atol=1e-15)
    assert np.all(np.abs(res.x[:N] - qdot_prev) <= a + 1e-15)  # the hold respects the accel limit
    assert np.all(np.abs(res.x[:N]) <= np.abs(qdot_prev))       # and never speeds up
    assert res.x[N] == 0.0


def test_hold_stops_at_a_hard_joint_limit(kin):
    lim = SafetyLimits.from_kinematics(kin, qddot_max=2.0)
    filt = QpSafetyFilter(N, lim, DT)
    q = Q_HOME.copy()
    q[1] = lim.q_upper[1] - 0.004  # 4 mrad from the hard limit, moving toward it at 1.0 rad/s
    hold = filt.hold_command(q, np.r_[0, 1.0, 0, 0, 0, 0, 0])
    assert q[1] + DT * hold[1] <= lim.q_upper[1] + 1e-15
    np.testing.assert_allclose(hold[1], 0.4)  # the least deceleration that stops at the limit


def test_rcm_error_above_tolerance_holds(kin):
    filt = QpSafetyFilter(N, SafetyLimits.from_kinematics(kin, rcm_tolerance=0.003), DT)
    st = _home_state(kin)
    st["p_trocar"] = st["p_rcm"] + np.array([0.0, 0.004, 0.0])
    res = filt.filter(np.full(N + 1, 0.01), **st)
    assert not res.ok and "RCM error" in res.status and np.all(res.x == 0)


def test_infeasible_rcm_equality_holds(kin):
    """RCM correction demanded faster than the acceleration limit allows."""
    filt = QpSafetyFilter(N, SafetyLimits.from_kinematics(kin, qddot_max=0.01, rcm_tolerance=0.01), DT)
    st = _home_state(kin)
    st["p_trocar"] = st["p_rcm"] + np.array([0.004, 0.0, 0.0])
    res = filt.filter(np.zeros(N + 1), **st)
    assert not res.ok and "infeasible" in res.status and np.all(res.x == 0)


def test_huge_reference_is_limited_and_reports_active_constraints(kin):
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()])
    filt = QpSafetyFilter(N, lim, DT)
    st = _home_state(kin)
    qd = np.zeros(N)
    for _ in range(60):  # ramp up under the acceleration limit
        res = filt.filter(np.r_[1e6 * np.ones(N), 1e6], **{**st, "qdot_prev": qd})
        assert res.ok, res.status
        assert np.all(np.abs(res.x[:N] - qd) <= 2.0 * DT + 1e-9)
        qd = res.x[:N]
    assert np.linalg.norm(st["J_tip"] @ qd) <= 0.05 + 1e-9
    assert any(a.startswith("tip_speed") or a.startswith("accel") for a in res.active), res.active


def test_workspace_half_space_is_not_crossed(kin):
    kin.update(Q_HOME)
    plane_z = kin.p_tip[2] - 0.0002  # tissue 0.2 mm below the tip
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane(plane_z)], qddot_max=50.0)
    filt = QpSafetyFilter(N, lim, DT)
    st = _home_state(kin)
    # Reference: move the tip straight down at 25 mm/s keeping the RCM (within the tip speed box).
    M = np.vstack([np.c_[st["J_tip"], np.zeros(3)], st["J_rcm"]])
    x_ref = np.linalg.pinv(M) @ np.r_[0.0, 0.0, -0.025, 0.0, 0.0, 0.0]
    res = filt.filter(x_ref, **st)
    assert res.ok, res.status
    z_next = kin.p_tip[2] + DT * (st["J_tip"] @ res.x[:N])[2]
    assert z_next >= plane_z - 1e-9
    assert "workspace[0]" in res.active


def test_inside_the_margin_may_stay_or_leave_but_not_go_deeper(kin):
    lim = SafetyLimits.from_kinematics(kin, q_margin=0.1, qddot_max=50.0, v_tip_max=10.0)
    filt = QpSafetyFilter(N, lim, DT)
    kin.update(Q_HOME)
    q = Q_HOME.copy()
    q[6] = lim.q_upper[6] - 0.05  # joint 7 is inside its margin
    kin.update(q)
    lam = float(np.dot(TROCAR - kin.p_base, kin.p_tip - kin.p_base) / 0.38**2)
    J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
    p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
    st = dict(q=q, qdot_prev=np.zeros(N), lam=lam, J_rcm=J_rcm, p_rcm=p_rcm, p_trocar=p_rcm,
              J_tip=kin.J_tip.copy(), p_tip=kin.p_tip.copy())
    up, down = np.zeros(N + 1), np.zeros(N + 1)
    up[6], down[6] = 0.5, -0.5  # joint 7 spins the scope about its axis: RCM-neutral
    r_up, r_down, r_zero = filt.filter(up, **st), filt.filter(down, **st), filt.filter(np.zeros(N + 1), **st)
    assert r_up.ok and r_down.ok and r_zero.ok
    assert abs(r_up.x[6]) < 1e-9 and "q_limits[6]" in r_up.active
    assert r_down.x[6] < -0.4
    assert np.max(np.abs(r_zero.x)) < 1e-9


@pytest.mark.timeout(120)
def test_closed_loop_through_the_filter_converges_and_respects_limits(kin):
    """Law + filter on kinematics only: the limits slow it down but it still converges."""
    K = _camera_K()
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()])
    filt = QpSafetyFilter(N, lim, DT)
    law = IbvsRcmLaw()
    q, lam, qd = Q_HOME.copy(), LAM0, np.zeros(N)
    kin.update(q)
    P = kin.T_cam[:3, :3] @ np.array([0.03, 0.02, 0.08]) + kin.T_cam[:3, 3]
    f_d = np.array([CAM["width"] / 2.0, CAM["height"] / 2.0])
    px, rcm, ok = [], [], 0
    for _ in range(1500):
        kin.update(q)
        Pc = kin.T_cam[:3, :3].T @ (P - kin.T_cam[:3, 3])
        f = K[:2, :2] @ (Pc[:2] / Pc[2]) + K[:2, 2]
        out = law.compute(kin, K, f, f_d, 0.08, lam, 0.5, TROCAR)
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
        p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
        state = (q, qd, lam, J_rcm, p_rcm, TROCAR, kin.J_tip.copy(), kin.p_tip.copy())
        res = filt.filter(np.r_[out.qdot, out.lam_dot], *state)
        ok += res.ok
        assert max(violations(lim, res.x, *state).values()) < 1e-6
        px.append(np.linalg.norm(f - f_d))
        rcm.append(np.linalg.norm(p_rcm - TROCAR))
        qd = res.x[:N]
        q = q + DT * qd
        lam = lam + DT * res.x[N]
    assert ok == 1500
    assert px[-1] < 1.0 and max(rcm) < 1e-3
    assert abs(lam - 0.5) < 0.02


def _approach_plane(kin, decel, cycles=250):
    """Push the tip straight down (RCM-consistent) toward tissue 20 mm below it."""
    kin.update(Q_HOME)
    plane_z = kin.p_tip[2] - 0.02
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane(plane_z)], workspace_decel=decel)
    filt = QpSafetyFilter(N, lim, DT)
    q, lam, qd = Q_HOME.copy(), LAM0, np.zeros(N)
    holds, zs = 0, []
    for _ in range(cycles):
        kin.update(q)
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
        p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
        M = np.vstack([np.c_[kin.J_tip, np.zeros(3)], J_rcm])
        x_ref = np.linalg.pinv(M) @ np.r_[0.0, 0.0, -0.028, 0.0, 0.0, 0.0]
        res = filt.filter(x_ref, q, qd, lam, J_rcm, p_rcm, TROCAR, kin.J_tip, kin.p_tip)
        holds += not res.ok
        qd = res.x[:N]
        q = q + DT * qd
        lam = lam + DT * res.x[N]
        zs.append(kin.p_tip[2] - plane_z)
    return holds, np.array(zs)


@pytest.mark.timeout(120)
def test_braking_aware_workspace_limit_stops_at_the_tissue_without_infeasibility(kin):
    holds, gap = _approach_plane(kin, decel=0.5)
    assert holds == 0
    assert np.min(gap) > -1e-5          # never crosses the plane (up to the linearisation's
                                        # second-order error: about 1 um here)
    assert gap[-1] < 0.002              # and does get close to it
    # The plain one-step form (n . (p + dt v) <= b) lets the tip arrive at full speed and
    # then needs an instant stop that the acceleration limit forbids: the QP goes infeasible.
    holds_one_step, _ = _approach_plane(kin, decel=math.inf)
    assert holds_one_step > 0


def test_joint_approaching_its_limit_brakes_within_the_acceleration_limit(kin):
    lim = SafetyLimits.from_kinematics(kin, qddot_max=2.0, q_margin=0.05, v_tip_max=10.0)
    filt = QpSafetyFilter(N, lim, DT)
    q, qd = Q_HOME.copy(), np.zeros(N)
    q[6] = lim.q_upper[6] - 0.4
    kin.update(q)
    lam = float(np.dot(TROCAR - kin.p_base, kin.p_tip - kin.p_base) / 0.38**2)
    for _ in range(300):  # joint 7 spins the scope about its own axis: RCM-neutral
        kin.update(q)
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
        p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
        x_ref = np.zeros(N + 1)
        x_ref[6] = 1.2
        res = filt.filter(x_ref, q, qd, lam, J_rcm, p_rcm, p_rcm, kin.J_tip, kin.p_tip)
        assert res.ok, res.status
        assert abs(res.x[6] - qd[6]) <= 2.0 * DT + 1e-9
        qd = res.x[:N]
        q = q + DT * qd
        assert q[6] <= lim.q_upper[6] - lim.q_margin + 1e-9
    assert q[6] > lim.q_upper[6] - lim.q_margin - 1e-3 and abs(qd[6]) < 0.05


def test_check_max_is_the_largest_violation_of_check(kin):
    """The cycle's path uses check_max (fewer numpy calls); it must agree with check."""
    lim = SafetyLimits.from_kinematics(kin, workspace=[tissue_plane()])
    f = QpSafetyFilter(kin.n_joints, lim, 0.01)
    rng = np.random.default_rng(7)
    for _ in range(200):
        x_ref, _, state = random_problem(rng, kin, lim)
        for scale in (0.01, 0.3, 3.0):
            x = scale * rng.standard_normal(kin.n_joints + 1)
            assert f.check_max(x, *state) == pytest.approx(max(max(f.check(x, *state).values()), 0.0),
                                                           rel=1e-12, abs=1e-15)
