"""Fail-safe behaviour of ControllerCore without DDS: holds that brake within the joint
acceleration limit on the pivot, a clock that goes backwards, a flood of directions,
priority by channel, and braking after a cycle error."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lapcam_nodes.core.controller import MODE_ESTOP, MODE_FAULT, MODE_HOLD, MODE_TRACKING, rcm_point
from lapcam_nodes.core.kinematics import ScopeKinematics
from test_controller_core import CAM, Q0, ROBOT, feed, make

pytestmark = pytest.mark.timeout(120)
DT = 0.01


class Plant:
    """Kinematic arm integrating the commands, with a fixed tissue point as the tool tip."""

    def __init__(self, offset=(0.03, -0.02)):
        self.kin = ScopeKinematics(ROBOT["urdf_path"], ROBOT["joint_names"])
        self.kin.update(Q0)
        self.q = Q0.copy()
        self.target = self.kin.T_cam[:3, :3] @ np.array([offset[0], offset[1], 0.08]) + self.kin.T_cam[:3, 3]
        self.trocar = np.array(ROBOT["trocar_xyz"])

    def tip_pixel(self):
        self.kin.update(self.q)
        pc = self.kin.T_cam[:3, :3].T @ (self.target - self.kin.T_cam[:3, 3])
        return tuple(CAM.project(pc))

    def rcm_mm(self) -> float:
        self.kin.update(self.q)
        axis = self.kin.p_tip - self.kin.p_base
        lam = float(np.dot(self.trocar - self.kin.p_base, axis) / np.dot(axis, axis))
        return 1e3 * float(np.linalg.norm(rcm_point(self.kin.p_base, self.kin.p_tip, lam) - self.trocar))

    def apply(self, qdot):
        self.q = self.q + DT * np.asarray(qdot)


def run_until_moving(c, plant, k0=0, cycles=40):
    """Track a far-off tip until the arm moves fast; returns the next cycle index."""
    for k in range(k0, k0 + cycles):
        feed(c, k * DT, q=plant.q, tool=plant.tip_pixel())
        out = c.step(k * DT)
        assert out.mode == MODE_TRACKING
        plant.apply(out.qdot)
    assert np.abs(out.qdot).max() > 5 * c._a_dt.max(), "the arm must be moving fast for this test"
    return k0 + cycles, out.qdot


def brake_run(c, plant, k, make_hold, cycles=80):
    """Cycles after a hold begins: commands sent, and the RCM error of the integrated arm."""
    sent, rcm, outs = [], [], []
    for j in range(cycles):
        make_hold(c, plant, k + j)
        out = c.step((k + j) * DT)
        outs.append(out)
        sent.append(out.qdot.copy())
        plant.apply(out.qdot)
        rcm.append(plant.rcm_mm())
    return np.array(sent), np.array(rcm), outs


def _tool_lost(c, plant, k):
    feed(c, k * DT, q=plant.q, tool=(math.nan, math.nan), visible=False)


def _joints_stale(c, plant, k):  # the arm driver stopped reporting: only the image stays fresh
    c.set_image(k * DT, CAM.width, CAM.height)


def _voice_stop(c, plant, k):
    c.set_voice_stop(True)
    feed(c, k * DT, q=plant.q, tool=plant.tip_pixel())


def _estop(c, plant, k):
    c.set_estop(True)
    feed(c, k * DT, q=plant.q, tool=plant.tip_pixel())


@pytest.mark.parametrize("make_hold,mode,how", [
    (_tool_lost, MODE_HOLD, {"QP", "at rest"}),
    (_voice_stop, MODE_HOLD, {"QP", "at rest"}),
    (_joints_stale, MODE_HOLD, {"scaled", "at rest"}),
    (_estop, MODE_ESTOP, {"scaled", "at rest"}),
])
def test_holds_brake_within_the_acceleration_limit_on_the_pivot(make_hold, mode, how):
    c, plant = make(), Plant()
    k, moving = run_until_moving(c, plant)
    sent, rcm, outs = brake_run(c, plant, k, make_hold)
    a_dt = c._a_dt
    steps = np.abs(np.diff(np.vstack([moving, sent]), axis=0))
    assert np.all(steps <= a_dt * (1 + 1e-9) + 1e-12), f"acceleration limit broken: {steps.max(axis=0)}"
    assert not sent[-1].any(), "the arm must come to rest"
    first = next(i for i, o in enumerate(outs) if o.mode != MODE_TRACKING)   # stale: after its timeout
    if make_hold is not _joints_stale:
        assert first == 0
    v0 = sent[first - 1] if first else moving
    n_brake = int(np.argmax(~sent[first:].any(axis=1)))
    assert n_brake >= 2, "a hold from speed is a ramp, not an instant step"
    assert n_brake <= int(np.ceil(np.max(np.abs(v0) / a_dt))) + 1     # as fast as the limit allows
    assert rcm.max() < 0.5, f"RCM error during the hold {rcm.max():.3f} mm"
    assert all(o.mode == mode for o in outs[first:])
    assert {o.braking for o in outs[first:]} <= how
    # the status carries what was sent
    assert all(np.array_equal(o.qdot, s) for o, s in zip(outs, sent))


def test_rcm_fault_brakes_at_the_limit_and_says_so():
    c, plant = make(), Plant()
    k, moving = run_until_moving(c, plant)
    c.p.rcm_fault_mm = 0.0                       # the next cycle counts as a fault
    sent, _, outs = brake_run(c, plant, k, lambda c, p, k: feed(c, k * DT, q=p.q, tool=p.tip_pixel()), 60)
    assert outs[0].mode == MODE_FAULT and "RCM error" in outs[0].reason and outs[0].braking == "scaled"
    assert np.all(np.abs(np.diff(np.vstack([moving, sent]), axis=0)) <= c._a_dt + 1e-12)
    assert not sent[-1].any()


def test_clock_going_back_resets_freshness_and_holds_until_fresh_input():
    c, plant = make(), Plant()
    k, _ = run_until_moving(c, plant, k0=1000)
    t_back = 5.0                                    # /clock rewound by a looping bag
    out = c.step(t_back)
    assert out.mode == MODE_HOLD and "clock went back" in out.reason
    assert out.reason.startswith("resynchronising")
    # old samples do not look fresh on the rewound clock, however long we wait; and even fresh
    # ones wait out one staleness window on the new timeline
    for j in range(1, 60):
        c.set_image(t_back + j * DT, CAM.width, CAM.height)
        if j < 10:
            c.set_joint_state(t_back + j * DT, ROBOT["joint_names"], plant.q)
            c.set_tool(t_back + j * DT, True, *plant.tip_pixel(), 0.9)
        out = c.step(t_back + j * DT)
        assert out.mode == MODE_HOLD, j
        assert out.reason.startswith("resynchronising" if j < 30 else "joint_states stale")
    # fresh inputs on the new timeline: tracking resumes (resynchronised)
    feed(c, t_back + 0.6, q=plant.q, tool=plant.tip_pixel())
    out = c.step(t_back + 0.6)
    assert out.mode == MODE_TRACKING and "clock" not in out.reason
    assert c.clock_jumps == 1


def test_direction_flood_is_rate_limited_per_channel():
    c = make(mode="predictor")
    feed(c, 0.0)
    accepted = sum(c.set_direction(0.0 + i * 1e-4, 1, 0, 0, "predictor") for i in range(10_000))  # 10 kHz for 1 s
    assert accepted == pytest.approx(c.p.max_direction_rate_hz, abs=1)
    assert c.dropped["predictor"] == 10_000 - accepted
    # a stream at the control rate (100 Hz) passes untouched
    c2 = make(mode="predictor")
    assert all(c2.set_direction(k * DT, 1, 0, 0, "predictor") for k in range(300))
    assert any("flood" in r for r in c.rejections)
    # the voice channel has its own budget: a predictor flood does not silence the surgeon
    assert c.set_direction(0.5, 0, 1, 0, "voice")
    # once the flood stops the predictor channel accepts again
    assert c.set_direction(1.5, 1, 0, 0, "predictor")


def test_priority_comes_from_the_channel_not_the_message():
    c = make(mode="predictor")
    feed(c, 0.0)
    # the node passes the topic's channel; a predictor-topic message that says "voice" in its
    # own source field arrives here as "predictor" and ranks as one
    c.set_direction(0.0, 0, 1, 0, "predictor", strategy="claims: voice")
    c.set_direction(0.0, 1, 0, 0, "voice")
    assert c.step(0.0).source == "voice"
    c.set_voice_stop(True)
    c.set_voice_stop(False)                       # a stop drops the voice direction
    assert c.step(0.0).source == "predictor"


def test_brake_on_error_ramps_down_without_the_model():
    c, plant = make(), Plant()
    _, moving = run_until_moving(c, plant)
    sent = [c.brake_on_error("cycle error: test").qdot for _ in range(100)]
    assert np.all(np.abs(np.diff(np.vstack([moving, sent]), axis=0)) <= c._a_dt + 1e-12)
    assert not sent[-1].any()


def test_latches_report_what_holds_the_arm():
    c = make()
    c.set_voice_stop(True)
    c.set_cleaning_state(6, math.nan, [], "view not recovered")
    c.set_estop(True)
    assert c.latches() == {"estop": True, "estop_input_released": False, "fault": "",
                           "voice_stop": True, "cleaning_state": 6}


def test_after_a_joint_state_gap_the_ramp_starts_from_the_measured_velocity():
    """The arm side's watchdog stopped the arm while joint_states were missing (a restarted
    driver): the next commands must ramp up from rest, not from the last command sent."""
    c, plant = make(), Plant()
    k, moving = run_until_moving(c, plant)
    k += 30                                          # 0.3 s without joint_states: the arm stopped
    feed(c, k * DT, q=plant.q, tool=plant.tip_pixel())
    c.set_joint_state(k * DT, ROBOT["joint_names"], plant.q, np.zeros(7))
    out = c.step(k * DT)
    assert np.abs(out.qdot).max() <= c._a_dt.max() + 1e-12, "a jump from rest to the old speed"


def test_a_fresh_tip_from_a_stale_image_holds():
    """The tracker stamps its observation with the image's capture time: a tip found in a frame
    that waited in a queue is as old as that frame, however recently it arrived."""
    c = make()
    t = 5.0
    c.set_joint_state(t, ROBOT["joint_names"], Q0)
    c.set_image(t, CAM.width, CAM.height, stamp=t - 0.01)
    c.set_tool(t, True, 420.0, 300.0, 0.9, stamp=t - 0.01)
    assert c.step(t).mode == MODE_TRACKING
    t += 0.01
    c.set_joint_state(t, ROBOT["joint_names"], Q0)
    c.set_image(t, CAM.width, CAM.height, stamp=t - 0.01)
    c.set_tool(t, True, 420.0, 300.0, 0.9, stamp=t - 1.0)        # arrived now, seen a second ago
    out = c.step(t)
    assert out.mode == MODE_HOLD and "tool stale" in out.reason, out.reason
    t += 0.01
    c.set_joint_state(t, ROBOT["joint_names"], Q0)
    c.set_image(t, CAM.width, CAM.height, stamp=t - 1.0)         # the frame itself is a second old
    c.set_tool(t, True, 420.0, 300.0, 0.9, stamp=t - 0.01)
    out = c.step(t)
    assert out.mode == MODE_HOLD and "image stale" in out.reason, out.reason
    # a stamp from the future (another clock) or none counts as the arrival time: never fresher
    t += 0.01
    c.set_joint_state(t, ROBOT["joint_names"], Q0)
    c.set_image(t, CAM.width, CAM.height, stamp=t + 100.0)
    c.set_tool(t, True, 420.0, 300.0, 0.9, stamp=0.0)
    assert c.step(t).mode == MODE_TRACKING
