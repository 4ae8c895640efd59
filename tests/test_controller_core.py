"""ControllerCore without DDS: arbitration, staleness, latches, input validation, and the
closed loop on kinematics with every command checked against the filter's limits."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from lapcam_nodes.core.controller import (MODE_CLEANING, MODE_ESTOP, MODE_FAULT, MODE_HOLD, MODE_TRACKING,
                                          ControllerCore, ControllerParams)
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.camera import CameraModel

pytestmark = pytest.mark.timeout(120)
ROBOT = yaml.safe_load(Path("config/robot.yaml").read_text())["/**"]["ros__parameters"]
Q0 = np.array(ROBOT["initial_joint_positions"])
CAM = CameraModel()


def make(mode="baseline", **kw) -> ControllerCore:
    kin = ScopeKinematics(ROBOT["urdf_path"], ROBOT["joint_names"])
    return ControllerCore(ControllerParams(mode=mode, **kw), kin, CAM.K, (CAM.width, CAM.height),
                          np.array(ROBOT["trocar_xyz"]), ROBOT["scope_length"], ROBOT["lambda_initial"])


def feed(c: ControllerCore, t: float, q=Q0, tool=(420.0, 300.0), visible=True):
    c.set_joint_state(t, ROBOT["joint_names"], q)
    c.set_image(t, CAM.width, CAM.height)
    if tool is not None:
        c.set_tool(t, visible, tool[0], tool[1], 0.9)


def test_baseline_tracks_and_holds_without_tool():
    c = make()
    feed(c, 0.0)
    out = c.step(0.0)
    assert out.mode == MODE_TRACKING and out.source == "baseline"
    assert np.abs(out.qdot).max() > 0 and out.rcm_error_mm < 0.1
    assert out.feature_desired == (320.0, 240.0)
    feed(c, 0.01, visible=False, tool=(math.nan, math.nan))
    out = c.step(0.01)
    assert out.mode == MODE_HOLD and out.reason == "tool not visible" and not out.qdot.any()


@pytest.mark.parametrize("what,reason", [("joints", "joint_states stale"), ("image", "image stale"),
                                         ("tool", "tool stale")])
def test_each_stale_input_holds(what, reason):
    c = make()
    feed(c, 0.0)
    t = 1.0
    if what != "joints":
        c.set_joint_state(t, ROBOT["joint_names"], Q0)
    if what != "image":
        c.set_image(t, CAM.width, CAM.height)
    if what != "tool":
        c.set_tool(t, True, 420.0, 300.0, 0.9)
    out = c.step(t)
    assert out.mode == MODE_HOLD and out.reason == reason and not out.qdot.any()


def test_invalid_inputs_rejected_and_never_move():
    c = make()
    feed(c, 0.0)
    bad_q = Q0.copy()
    bad_q[2] = np.inf
    assert not c.set_joint_state(0.5, ROBOT["joint_names"], bad_q)
    assert not c.set_joint_state(0.5, ROBOT["joint_names"], Q0[:6])
    assert not c.set_tool(0.5, True, math.nan, 10.0, 0.9)
    assert not c.set_tool(0.5, True, 5000.0, 10.0, 0.9)
    assert not c.set_tool(0.5, True, 10.0, 10.0, 7.0)
    assert not c.set_image(0.5, 320, 240)
    assert not c.set_direction(0.5, 2, 0, 0, "predictor")
    assert not c.set_direction(0.5, 0.5, 0, 0, "predictor")
    assert not c.set_direction(0.5, 1, 0, 0, "predictor", ttl=math.nan)
    assert not c.set_cleaning(math.nan)
    assert len(c.rejections) == 10
    out = c.step(0.5)  # nothing fresh was accepted
    assert out.mode == MODE_HOLD and not out.qdot.any()


def test_estop_latches_until_reset():
    c = make()
    feed(c, 0.0)
    c.set_estop(True)
    for k in range(5):
        feed(c, 0.01 * k)
        out = c.step(0.01 * k)
        assert out.mode == MODE_ESTOP and not out.qdot.any()
    ok, why = c.reset()                      # the button still reads pressed: refused, and said why
    assert not ok and "still reads pressed" in why
    out = c.step(0.04)
    assert out.mode == MODE_ESTOP and "reset refused" in out.reason
    c.set_estop(False)                       # released: now the reset may clear the latch
    assert c.step(0.04).mode == MODE_ESTOP
    ok, why = c.reset()
    assert ok and "e-stop" in why
    assert c.step(0.04).mode == MODE_TRACKING
    c.set_estop(True)                        # a new press needs a new release
    c.set_estop(False)
    c.set_estop(True)
    assert not c.reset()[0]


def test_rcm_fault_latches():
    c = make(rcm_fault_mm=2.0)
    q = Q0.copy()
    q[0] += 0.05  # swings the shaft off the trocar by centimetres
    feed(c, 0.0, q=q)
    out = c.step(0.0)
    assert out.mode == MODE_FAULT and "RCM error" in out.reason and not out.qdot.any()
    feed(c, 0.01)
    assert c.step(0.01).mode == MODE_FAULT
    c.reset()
    assert c.step(0.01).mode == MODE_TRACKING


def test_arbitration_order():
    c = make(mode="predictor")
    feed(c, 0.0)
    assert c.step(0.0).reason == "no fresh direction command"
    c.set_direction(0.0, 1, 0, 0, "predictor")
    out = c.step(0.0)
    assert out.source == "predictor" and out.feature_desired[0] == pytest.approx(420.0 - 40.0)
    c.set_direction(0.0, 0, -1, 0, "voice")
    out = c.step(0.0)
    assert out.source == "voice" and out.feature_desired[1] == pytest.approx(300.0 + 40.0)
    c.set_voice_stop(True)
    assert c.step(0.0).reason.startswith("voice stop")
    c.set_cleaning(0.9)                      # the surgeon's stop outranks an automatic cleaning
    out = c.step(0.0)
    assert out.mode == MODE_HOLD and out.reason.startswith("voice stop")
    c.set_voice_stop(False)                  # resume: the sequence goes on
    out = c.step(0.0)
    assert out.mode == MODE_CLEANING and out.lam_d == 0.9
    c.set_estop(True)
    assert c.step(0.0).mode == MODE_ESTOP
    c.set_estop(False)
    assert c.reset()[0]
    c.set_cleaning(None)
    # "stop" dropped the pending voice direction; a new one expires after its TTL (2 s)
    feed(c, 1.0)
    assert c.step(1.0).reason == "no fresh direction command"
    c.set_direction(1.0, 0, 1, 0, "voice")
    assert c.step(1.0).source == "voice"
    feed(c, 3.5)
    assert c.step(3.5).reason == "no fresh direction command"


def test_closed_loop_on_kinematics_centres_a_fixed_point_within_limits():
    """The loop the demo runs, without pybullet: a fixed 3D point seen by the camera."""
    c = make()
    kin = ScopeKinematics(ROBOT["urdf_path"], ROBOT["joint_names"])
    kin.update(Q0)
    # A point on the tissue 80 mm ahead, offset so it projects well off-centre.
    p_cam = np.array([0.025, -0.015, 0.08])
    target = kin.T_cam[:3, :3] @ p_cam + kin.T_cam[:3, 3]
    q = Q0.copy()
    dt = 0.01
    errs, rcm = [], []
    for k in range(600):
        kin.update(q)
        pc = kin.T_cam[:3, :3].T @ (target - kin.T_cam[:3, 3])
        uv = CAM.project(pc)
        feed(c, k * dt, q=q, tool=tuple(uv))
        out = c.step(k * dt)
        assert out.qp_ok and out.mode == MODE_TRACKING
        assert np.all(np.abs(out.qdot) <= c.filter.limits.qdot_max + 1e-9)
        assert out.tip_speed <= c.filter.limits.v_tip_max + 1e-6
        q = q + dt * out.qdot
        errs.append(np.linalg.norm(uv - [320, 240]))
        rcm.append(out.rcm_error_mm)
    assert errs[0] > 100 and errs[-1] < c.p.feature_deadband_px + 1.0
    assert max(rcm) < 0.5


def _direction_run(schedule):
    """Directions streamed every cycle on kinematics, ``schedule`` = [(du, dv, dz, seconds)];
    a tissue point 80 mm ahead is the tool.  Returns its depth, lambda and pixel per cycle."""
    c = make(mode="predictor")
    kin = ScopeKinematics(ROBOT["urdf_path"], ROBOT["joint_names"])
    kin.update(Q0)
    target = kin.T_cam[:3, :3] @ np.array([0.0, 0.0, 0.08]) + kin.T_cam[:3, 3]
    q, dt, depth, lam, uv = Q0.copy(), 0.01, [], [], []
    k, vetoes = 0, 0
    for du, dv, dz, seconds in schedule:
        for _ in range(int(round(seconds / dt))):
            kin.update(q)
            pc = kin.T_cam[:3, :3].T @ (target - kin.T_cam[:3, 3])
            uv.append(CAM.project(pc))
            feed(c, k * dt, q=q, tool=tuple(uv[-1]))
            c.set_direction(k * dt, du, dv, dz, "predictor", ttl=0.5)
            out = c.step(k * dt)
            assert out.qp_ok
            # at a switch of direction (dz -> du) the acceleration limit can keep the first
            # filtered command off the new task for a cycle: the veto brakes that one cycle
            vetoes += out.mode != MODE_TRACKING
            assert out.mode == MODE_TRACKING or "move the view away" in out.reason
            assert vetoes <= len(schedule) - 1
            depth.append(pc[2])
            lam.append(out.lam)
            q = q + dt * out.qdot
            k += 1
    return np.array(depth), np.array(lam), np.array(uv)


def test_lateral_directions_hold_the_depth():
    """A lateral direction pans; it must not slide the shaft through the trocar.  Before the
    law's depth row (ibvs.py, hold_depth) 2 s of du = +1 took the camera 46 mm closer."""
    L = ROBOT["scope_length"]
    for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        depth, lam, uv = _direction_run([(du, dv, 0, 2.0)])
        assert np.linalg.norm(uv[-1] - uv[0]) > 100            # the view did pan
        assert abs(lam[-1] - lam[0]) * L < 1e-3
        assert abs(depth[-1] - depth[0]) < 3e-3                 # pivot geometry only
    # dz still moves the depth, and the depth then holds where the command left it
    depth, lam, _ = _direction_run([(0, 0, 1, 1.0), (1, 0, 0, 1.0)])
    assert depth[0] - depth[99] > 3e-3                          # advanced (~5 mm in 1 s)
    # then held while panning, from the end of the push's ramp out (depth_ramp_s) on
    ramp = int(round(ControllerParams().depth_ramp_s * 100)) + 5
    assert abs(lam[-1] - lam[100 + ramp]) * L < 1e-3


@pytest.mark.timeout(60)
def test_warm_up_changes_nothing_a_cycle_sees():
    """The node's start-up pass through law and filter leaves inputs, latches and the last
    command alone: the first cycle after it is the first cycle without it."""
    a, b = make(), make()
    b.warm_up(Q0)
    assert b.step(0.0).reason == "joint_states stale"      # no input was invented
    a.step(0.0)
    for c in (a, b):
        feed(c, 0.01)
    oa, ob = a.step(0.01), b.step(0.01)
    assert oa.mode == ob.mode == MODE_TRACKING
    np.testing.assert_allclose(ob.qdot, oa.qdot, rtol=0, atol=1e-12)
