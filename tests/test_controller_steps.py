"""The cycle's named steps on their own: arbitration as a pure function, the vetoes, the
position interface in the core, and the roll axis (droll) executed by the product law."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.controller import (MODE_CLEANING, MODE_TRACKING, ControllerParams, Direction,
                                          Hold, Inputs, Target, ToolSample, arbitrate, controller_from_params)
from lapcam_nodes.core.params import ros_params

pytestmark = pytest.mark.timeout(120)
ROBOT = ros_params("config/robot.yaml")
Q0 = np.array(ROBOT["initial_joint_positions"])
PP = np.array([330.0, 250.0])
P = ControllerParams()
L = 0.38


def arb(inp, t=1.0, lam=0.55, p=P):
    return arbitrate(t, lam, Q0, inp, p, PP, L, 0.5, (640, 480))


def tool(t=1.0, visible=True, u=420.0, v=300.0):
    return ToolSample(visible, u, v, 0.9, math.nan, t)


def direction(source, du=1, dv=0, dz=0, t=1.0, ttl=0.5, droll=None):
    return Direction(du, dv, dz, source, t, ttl, droll=droll)


# ------------------------------------------------------------------ arbitration (pure)
def test_arbitration_baseline_targets_the_principal_point():
    out = arb(Inputs(tool=tool()))
    assert isinstance(out, Target) and out.source == "baseline" and out.mode == MODE_TRACKING
    np.testing.assert_array_equal(out.f_d, PP)
    assert out.lam_d == 0.5 and not out.hold_depth
    near = arb(Inputs(tool=tool(u=333.0, v=252.0)))            # inside the deadband: stay
    np.testing.assert_array_equal(near.f_d, near.f)
    assert arb(Inputs(tool=tool(visible=False))).reason == "tool not visible"
    assert arb(Inputs(tool=tool(t=0.0))).reason == "tool stale"
    assert arb(Inputs()).reason == "tool not visible"


def test_arbitration_order_is_a_pure_function_of_the_inputs():
    inp = Inputs(tool=tool(), predictor=direction("predictor", du=1), voice=direction("voice", dv=-1))
    before = repr(inp)
    out = arb(inp)
    assert out.source == "voice" and out.f_d[1] == pytest.approx(300.0 + 40.0) and out.hold_depth
    assert repr(inp) == before                                   # read only
    inp.voice = None
    assert arb(inp).source == "predictor" and arb(inp).f_d[0] == pytest.approx(420.0 - 40.0)
    inp.cleaning_lambda = 0.8
    c = arb(inp)
    assert c.source == "cleaning" and c.mode == MODE_CLEANING and c.lam_d == 0.8
    inp.cleaning_q = Q0 + 0.1
    c = arb(inp)
    np.testing.assert_allclose(c.x_ref, np.r_[np.full(7, 0.1 * P.k_joint), 0.0])
    inp.cleaning_hold = "cleaning: waiting"
    assert arb(inp).mode == MODE_CLEANING and arb(inp).reason == "cleaning: waiting"
    inp.cleaning_state, inp.cleaning_received = 3, 0.0           # not re-announced within 1 s
    assert arb(inp, t=1.5).reason == "cleaning supervisor silent: holding"
    inp.voice_stop = True
    assert isinstance(arb(inp), Hold) and arb(inp).reason.startswith("voice stop")


def test_arbitration_holds_the_depth_of_a_direction_stream():
    inp = Inputs(tool=tool(), predictor=direction("predictor", du=0, dz=1))
    out = arb(inp, lam=0.55)
    assert out.lam_d == pytest.approx(0.55 - 5e-3 / L) and out.lam_hold == 0.55
    inp.lam_hold = out.lam_hold
    inp.predictor = direction("predictor", du=1, dz=0)
    out = arb(inp, lam=0.54)                                     # depth drifted: servo back to the held one
    assert out.lam_d == 0.55 and out.lam_hold == 0.55
    assert arb(Inputs(tool=tool()), p=ControllerParams(mode="predictor")).reason == "no fresh direction command"
    assert arb(Inputs(predictor=direction("predictor", t=0.0))).reason == "tool not visible"   # expired


def test_the_baseline_keeps_the_depth_a_direction_command_chose():
    # without a chosen depth the baseline goes to its own; with one (where the last direction
    # command left the scope) it stays there: a "zoom in" outlives the command
    assert arb(Inputs(tool=tool()), lam=0.55).lam_d == 0.5
    out = arb(Inputs(tool=tool(), lam_chosen=0.53), lam=0.55)
    assert out.source == "baseline" and out.lam_d == 0.53
    assert arb(Inputs(tool=tool(), lam_chosen=0.53), p=ControllerParams(mode="predictor")).reason \
        == "no fresh direction command"


def test_a_zoom_command_stays_after_it_expires_in_baseline_mode():
    c = make()
    q, t = Q0.copy(), 0.0

    def cycle():
        nonlocal q, t
        feed(c, t, q=q, uv=(330.0, 250.0))
        out = c.step(t)
        q, t = q + 0.01 * out.qdot, t + 0.01                 # the arm follows the command
        return out

    for _ in range(50):                                   # settle on the baseline
        cycle()
    assert c.inp.lam_chosen is None
    c.set_direction(t, 0, 0, 1, "voice", ttl=0.3)         # one "closer" command
    while (out := cycle()).source == "voice":
        pass
    assert out.source == "baseline"
    for _ in range(100):                                  # a second later: held there, not pulled back
        out = cycle()
    chosen = c.inp.lam_chosen                             # where the command's motion ended (its ramp out)
    assert chosen is not None and chosen < c.lam_d_baseline - 1e-3
    assert out.lam_d == pytest.approx(chosen) and out.lam == pytest.approx(chosen, abs=2e-4)
    c._observe_clock(t - 10.0)                            # a new timeline forgets it
    assert c.inp.lam_chosen is None


def test_a_depth_command_ramps_in_and_out_and_a_stop_is_not_ramped():
    c = make(mode="predictor")
    q, t = Q0.copy(), 0.0
    step = c.p.s_z_mm * 1e-3 / c.L
    n_ramp = int(round(c.p.depth_ramp_s / c.dt))

    def cycle():
        nonlocal q, t
        feed(c, t, q=q, uv=(330.0, 250.0))
        out = c.step(t)
        q, t = q + c.dt * out.qdot, t + c.dt
        return out

    c.set_direction(t, 0, 0, 0, "predictor", ttl=0.3)
    cycle()
    pushes = []
    for _ in range(2 * n_ramp):                       # "closer" held: the push ramps to one step
        c.set_direction(t, 0, 0, 1, "predictor", ttl=0.3)
        out = cycle()
        pushes.append(out.lam_d - out.lam)
    assert pushes[0] == pytest.approx(-step / n_ramp, rel=0.05)      # not the whole step at once
    assert pushes[n_ramp] == pytest.approx(-step, rel=1e-6)          # the whole step after depth_ramp_s
    for _ in range(n_ramp + 2):                       # then "hold": it ramps out, the scope comes to rest
        c.set_direction(t, 0, 0, 0, "predictor", ttl=0.3)
        out = cycle()
    rest = out.lam
    for _ in range(50):
        c.set_direction(t, 0, 0, 0, "predictor", ttl=0.3)
        out = cycle()
    assert out.lam_d == pytest.approx(rest, abs=1e-5) and out.lam == pytest.approx(rest, abs=1e-4)
    # a voice stop in the middle of a push brakes at once, and the push starts from zero after it
    for _ in range(n_ramp):
        c.set_direction(t, 0, 0, 1, "predictor", ttl=0.3)
        cycle()
    c.set_voice_stop(True)
    assert cycle().reason.startswith("voice stop") and c._depth_push == 0.0
    c.set_voice_stop(False)
    c.set_direction(t, 0, 0, 1, "predictor", ttl=0.3)
    out = cycle()
    assert out.lam_d - out.lam == pytest.approx(-step / n_ramp, rel=0.05)


def test_arbitration_carries_the_roll_axis():
    assert arb(Inputs(predictor=direction("predictor", du=0, droll=-1))).droll == -1
    # a zero direction without a roll axis: in predictor mode it holds the view, roll left free
    assert arb(Inputs(predictor=direction("predictor", du=0)), p=ControllerParams(mode="predictor")).droll is None
    # in baseline mode it leaves the view to the baseline (here without a tool: hold)
    assert arb(Inputs(predictor=direction("predictor", du=0))).reason == "tool not visible"
    assert arb(Inputs(tool=tool(), predictor=direction("predictor", du=0))).source == "baseline"


def test_baseline_mode_predictor_waits_while_the_tool_is_near_the_edge():
    # PP (330, 250) in a 640 x 480 image; keep_in 0.6: 192 px sideways, 144 px up or down
    pred = direction("predictor", du=1)
    inside = arb(Inputs(tool=tool(u=330.0 + 180.0, v=250.0), predictor=pred))
    assert inside.source == "predictor"
    out = arb(Inputs(tool=tool(u=330.0 + 200.0, v=250.0), predictor=pred))
    assert out.source == "baseline"
    np.testing.assert_array_equal(out.f_d, PP)              # the baseline centres it first
    assert arb(Inputs(tool=tool(u=330.0, v=250.0 - 150.0), predictor=pred)).source == "baseline"
    # the surgeon's voice is not limited, nor is predictor mode (no baseline to hand over to)
    assert arb(Inputs(tool=tool(u=330.0 + 200.0), voice=direction("voice", du=1))).source == "voice"
    assert arb(Inputs(tool=tool(u=330.0 + 200.0), predictor=pred), p=ControllerParams(mode="predictor")).source == "predictor"
    # >= 1: the predictor drives anywhere in the image
    anywhere = ControllerParams(predictor_keep_in=1.0)
    assert arb(Inputs(tool=tool(u=330.0 + 300.0), predictor=pred), p=anywhere).source == "predictor"
    # without a usable tool the predictor still drives (nothing to centre)
    assert arb(Inputs(tool=tool(u=330.0 + 200.0, visible=False), predictor=pred)).source == "predictor"


def test_baseline_withdraws_to_the_working_depth_when_the_tool_stays_lost():
    # arb's working depth is 0.5; lam 0.45 is deeper (lam grows as the scope withdraws)
    lost = Inputs(tool=tool(visible=False), tool_seen=-0.5)              # unseen for 1.5 s
    out = arb(lost, lam=0.45)
    assert isinstance(out, Target) and out.source == "baseline" and out.lam_d == 0.5 and out.forget_chosen
    np.testing.assert_array_equal(out.f_d, out.f)                         # laterally still
    lost.lam_chosen = 0.42                                                # a chosen depth is given up too
    assert arb(lost, lam=0.45).lam_d == 0.5
    # hold: not long enough unseen, at or beyond the working depth, a stale tracker, or switched off
    assert arb(Inputs(tool=tool(visible=False), tool_seen=0.5), lam=0.45).reason == "tool not visible"
    assert arb(lost, lam=0.5).reason == "tool not visible"
    assert arb(lost, lam=0.55).reason == "tool not visible"               # never advances
    assert arb(Inputs(tool=tool(t=0.0, visible=False), tool_seen=-0.5), lam=0.45).reason == "tool not visible"
    assert arb(Inputs(), lam=0.45).reason == "tool not visible"
    assert arb(lost, lam=0.45, p=ControllerParams(lost_withdraw_s=0.0)).reason == "tool not visible"
    assert arb(lost, lam=0.45, p=ControllerParams(mode="predictor")).reason == "no fresh direction command"


def test_core_withdraws_after_a_lost_tool_and_forgets_the_chosen_depth():
    c = make()
    q, t = Q0.copy(), 0.0

    def cycle(visible=True):
        nonlocal q, t
        c.set_joint_state(t, ROBOT["joint_names"], q)
        c.set_camera_info(t, CameraModel().K.ravel(), 640, 480)
        c.set_tool(t, visible, 330.0 if visible else math.nan, 250.0 if visible else math.nan, 0.9)
        out = c.step(t)
        q, t = q + 0.01 * out.qdot, t + 0.01
        return out

    for _ in range(20):
        cycle()
    c.set_direction(t, 0, 0, 1, "voice", ttl=0.3)                       # "closer"
    for _ in range(100):
        cycle()
    deep = c.inp.lam_chosen
    assert deep is not None and deep < c.lam_d_baseline - 1e-3
    outs = [cycle(visible=False) for _ in range(99)]                      # < lost_withdraw_s (1 s)
    assert all(o.mode != MODE_TRACKING for o in outs) and outs[-1].reason == "tool not visible"
    for _ in range(200):
        out = cycle(visible=False)
    assert out.source == "baseline" and out.lam_d == pytest.approx(c.lam_d_baseline)
    assert c.inp.lam_chosen is None and out.lam > deep + 1e-3             # withdrawn, the chosen depth gone
    assert out.rcm_error_mm < 0.5


# ------------------------------------------------------------------ the steps of the core
def make(**kw):
    c = controller_from_params(ControllerParams(**kw), ROBOT, CameraModel())
    return c


def feed(c, t, q=Q0, uv=(420.0, 300.0)):
    c.set_joint_state(t, ROBOT["joint_names"], q)
    c.set_camera_info(t, CameraModel().K.ravel(), 640, 480)
    c.set_tool(t, True, uv[0], uv[1], 0.9)


def test_steps_alone_fresh_latches_pivot_veto():
    c = make()
    assert c.check_fresh(0.0).reason == "joint_states stale"
    feed(c, 0.0)
    assert c.check_fresh(0.0) is None and c.check_latches() is None
    c.set_estop(True)
    assert c.check_latches().emergency
    c.set_estop(False)
    c.reset()
    assert c.pivot_state() is None and c._rcm_mm < 0.1 and 0.5 < c._lam < 0.6
    target = arbitrate(0.0, c._lam, c.q, c.inp, c.p, c.principal_point, c.L, c.lam_d_baseline, (c.width, c.height))
    law = c.reference(target)
    assert law is not None and np.isfinite(c._x_ref).all()
    # a command that moves the view away from the target, worse than braking, is vetoed
    away = -c._x_ref.copy()
    assert c.veto(target, law, away).reason.endswith("away from the target")
    assert c.veto(target, law, c._x_ref.copy()) is None


def test_position_interface_integrates_in_the_core():
    c = make(command_interface="position")
    out = c.step(0.0)
    assert out.q_cmd is None                       # no joint state yet: nothing to send
    q = Q0.copy()
    for k in range(20):
        feed(c, 0.01 * k, q=q)
        out = c.step(0.01 * k)
        assert out.mode == MODE_TRACKING
        if k == 0:
            np.testing.assert_allclose(out.q_cmd, Q0 + 0.01 * out.qdot)
        q = out.q_cmd.copy()                       # an arm that follows the positions
    assert np.abs(q - Q0).max() > 1e-3
    v = make()
    feed(v, 0.0)
    assert v.step(0.0).q_cmd is None               # velocity interface: no positions


def _roll_run(droll, seconds=1.0):
    from lapcam_nodes.core.kinematics import ScopeKinematics

    c = make(mode="predictor")
    kin = ScopeKinematics(ROBOT["urdf_path"], ROBOT["joint_names"])
    kin.update(Q0)
    target = kin.T_cam[:3, :3] @ np.array([0.0, 0.0, 0.08]) + kin.T_cam[:3, 3]
    R0 = kin.T_cam[:3, :3].copy()
    q = Q0.copy()
    for k in range(int(seconds * 100)):
        kin.update(q)
        pc = kin.T_cam[:3, :3].T @ (target - kin.T_cam[:3, 3])
        feed(c, 0.01 * k, q=q, uv=tuple(CameraModel().project(pc)))
        c.set_direction(0.01 * k, 0, 0, 0, "predictor", ttl=0.5, droll=droll)
        out = c.step(0.01 * k)
        assert out.mode == MODE_TRACKING and out.qp_ok and out.rcm_error_mm < 0.5
        q = q + 0.01 * out.qdot
    kin.update(q)
    R = R0.T @ kin.T_cam[:3, :3]                   # rotation in the start camera frame
    return math.atan2(R[1, 0], R[0, 0]), np.linalg.norm(pc[:2] / pc[2])


def test_roll_axis_rotates_about_the_optical_axis():
    roll_p, off_p = _roll_run(+1)
    roll_m, _ = _roll_run(-1)
    roll_0, _ = _roll_run(0)
    # roll_rate 0.35 rad/s, but the joint speed cap (qddot_max x stop_time_s = 0.16 rad/s) binds
    cap = 2.0 * 0.08
    assert 0.6 * cap < roll_p < 1.05 * ControllerParams().gains.roll_rate and -0.35 < roll_m < -0.6 * cap
    assert abs(roll_0) < 0.01
    assert off_p < 0.02                            # the view stays centred while it rolls
