"""Two instruments with identities (core/instruments.py) and the framing targets built on them:
identities kept through a crossing and a short occlusion, the framing modes, and the controller
core's arbitration with both tools. No DDS."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lapcam_nodes.core.instruments import (FramingParams, InstrumentParams, InstrumentTracker,
                                           framing_target)
from lapcam_nodes.core.tool_tracker import TipDetection

pytestmark = pytest.mark.timeout(60)
W, H = 640, 480


def det(u, v, entry, conf=0.8):
    return TipDetection(True, float(u), float(v), conf, entry_uv=entry)


LEFT_PORT, RIGHT_PORT = (0.0, 400.0), (640.0, 380.0)


def crossing(t):
    """Tips that start on their own side, cross at t = 1 s and end on the other side."""
    a = 200.0 + 120.0 * t      # the left-port tool moves right
    b = 440.0 - 120.0 * t      # the right-port tool moves left
    return [det(a, 240.0 + 10 * math.sin(3 * t), LEFT_PORT), det(b, 250.0, RIGHT_PORT)]


def test_identities_come_from_the_entry_side_and_survive_a_crossing():
    tr = InstrumentTracker()
    ids_at = {}
    for k in range(60):            # 2 s at 30 fps; the tips meet at 1 s
        t = k / 30.0
        cands = crossing(t)
        if k % 2:
            cands = cands[::-1]     # candidate order means nothing
        out = tr.update(t, cands, W)
        ids_at[k] = {i.id: i for i in out}
    assert set(ids_at[5]) == {"left", "right"}
    first, last = ids_at[5], ids_at[59]
    assert first["left"].u < first["right"].u                  # at first sight: left tool on the left
    assert last["left"].u > last["right"].u                    # crossed, identity kept
    assert last["left"].entry_uv == LEFT_PORT and last["right"].entry_uv == RIGHT_PORT


def test_a_short_occlusion_keeps_the_identity_and_a_long_absence_ends_the_track():
    tr = InstrumentTracker(InstrumentParams(lost_s=0.5))
    t = 0.0
    for k in range(10):
        t = k / 30.0
        tr.update(t, [det(300, 200, LEFT_PORT), det(350, 260, RIGHT_PORT)], W)
    for k in range(10, 19):          # the right tool hidden for 0.3 s (it sits at the right port)
        t = k / 30.0
        out = tr.update(t, [det(300, 200, LEFT_PORT)], W)
        assert {i.id: i.visible for i in out} == {"left": True, "right": False}
    out = tr.update(19 / 30.0, [det(300, 200, LEFT_PORT), det(360, 262, RIGHT_PORT)], W)
    assert {i.id: i.visible for i in out} == {"left": True, "right": True}
    for k in range(20, 60):          # gone for 1.3 s: the track ends
        out = tr.update(k / 30.0, [det(300, 200, LEFT_PORT)], W)
    assert [i.id for i in out] == ["left"]


def test_a_one_frame_candidate_or_a_weak_one_is_not_an_instrument():
    tr = InstrumentTracker()
    tr.update(0.0, [det(100, 100, LEFT_PORT)], W)
    assert tr.update(0.04, [], W) == []                      # seen once: not acquired
    assert tr.update(0.08, [det(100, 100, LEFT_PORT, conf=0.1)], W) == []
    nan = TipDetection(True, math.nan, 100.0, 0.9)
    assert tr.update(0.12, [nan], W) == []
    with pytest.raises(ValueError):
        tr.update(math.nan, [], W)


def test_time_going_back_restarts_the_identities():
    tr = InstrumentTracker(InstrumentParams(acquire_count=1))
    tr.update(5.0, [det(500, 200, RIGHT_PORT)], W)
    out = tr.update(1.0, [det(100, 200, LEFT_PORT)], W)   # a looping bag
    assert [(i.id, i.u) for i in out] == [("left", 100.0)]


def test_framing_modes():
    L, lam, base = 0.38, 0.5, 0.5
    tips = [(100.0, 240.0), (500.0, 240.0)]
    f, lam_d = framing_target(tips, (W, H), lam, base, L, FramingParams(mode="primary"))
    assert tuple(f) == tips[0] and lam_d == base
    f, lam_d = framing_target(tips, (W, H), lam, base, L, FramingParams(mode="midpoint"))
    assert tuple(f) == (300.0, 240.0) and lam_d == base
    fit = FramingParams(mode="fit", fit_spread=0.5, fit_band=0.1, fit_gain_mm=40.0, fit_max_out_mm=30.0,
                        fit_max_in_mm=10.0)
    _, lam_d = framing_target([(150.0, 240.0), (450.0, 240.0)], (W, H), lam, base, L, fit)   # 0.47: in band
    assert lam_d == lam
    wide = [(10.0, 240.0), (630.0, 240.0)]                                  # spread 0.97: withdraw
    _, lam_d = framing_target(wide, (W, H), lam, base, L, fit)
    assert lam_d == pytest.approx(lam + 40e-3 * (620 / 640 - 0.6) / L)
    _, lam_d = framing_target(wide, (W, H), lam, base, L, fit, centred=False)   # withdrawing never waits
    assert lam_d > lam
    close = [(300.0, 240.0), (340.0, 250.0)]                                # spread 0.06: advance ...
    _, lam_d = framing_target(close, (W, H), lam, base, L, fit)
    assert lam_d < lam
    _, lam_d = framing_target(close, (W, H), lam, base, L, fit, centred=False)  # ... once centred
    assert lam_d == lam
    _, lam_d = framing_target(close, (W, H), base - 0.2, base, L, fit)      # never past fit_max_in_mm
    assert lam_d == pytest.approx(base - 10e-3 / L)
    _, lam_d = framing_target(wide, (W, H), base + 0.2, base, L, fit)       # never past fit_max_out_mm
    assert lam_d == pytest.approx(base + 30e-3 / L)
    f, lam_d = framing_target(tips[:1], (W, H), base + 0.1, base, L, fit)   # one tool: follow it ...
    assert tuple(f) == tips[0] and lam_d == base + 0.1                      # ... at the depth it has
    mid = FramingParams(mode="midpoint")
    assert framing_target(tips[:1], (W, H), base + 0.1, base, L, mid)[1] == base
    with pytest.raises(ValueError):
        FramingParams(mode="both")


def test_framing_by_strategy_entries():
    p = FramingParams(mode="primary", by_strategy=("stable_hold=fit", " local_workspace_shift = midpoint ", ""))
    assert p.mode_for("stable_hold") == "fit" and p.mode_for("stable_hold#2") == "fit"
    assert p.mode_for("local_workspace_shift") == "midpoint"
    assert p.mode_for("depth_approach") == "primary" and p.mode_for("") == "primary"
    assert FramingParams(mode="midpoint").mode_for("stable_hold") == "midpoint"
    for bad in (("stable_hold",), ("stable_hold=both",), ("=fit",), ("a=fit", "a=midpoint")):
        with pytest.raises(ValueError, match="by_strategy"):
            FramingParams(by_strategy=bad)


def _core(framing: str, **flat_extra):
    from pathlib import Path

    from lapcam_nodes.core.camera import CameraModel
    from lapcam_nodes.core.controller import controller_from_params
    from lapcam_nodes.core.params import ros_params

    root = Path(__file__).resolve().parents[1]
    robot = ros_params(root / "config" / "robot.yaml")
    robot["urdf_path"] = str(root / robot["urdf_path"])
    flat = ros_params(root / "config" / "controller.yaml")
    flat["framing.mode"] = framing
    flat.update(flat_extra)
    cam = CameraModel.from_params(ros_params(root / "config" / "camera.yaml"))
    core = controller_from_params(flat, robot, cam)
    core.set_joint_state(0.0, list(robot["joint_names"]), np.array(robot["initial_joint_positions"], float))
    core.set_camera_info(0.0, cam.K.ravel(), cam.width, cam.height)
    return core


@pytest.mark.parametrize("framing", ["primary", "midpoint", "fit"])
def test_the_baseline_frames_both_tools_when_asked_and_follows_one_otherwise(framing):
    from lapcam_nodes.core.controller import MODE_TRACKING

    core = _core(framing)
    core.set_tool(0.0, True, 420.0, 200.0, 0.9)
    assert core.set_instruments(0.0, [(True, 420.0, 200.0, 0.9), (True, 120.0, 300.0, 0.8)])
    out = core.step(0.01)
    assert out.mode == MODE_TRACKING
    want = (420.0, 200.0) if framing == "primary" else (270.0, 250.0)
    assert out.feature == pytest.approx(want)
    # the second tool stale (no update for longer than tool_timeout): back to the primary tool
    core.set_joint_state(0.5, core.kin.joint_names, core.q)
    core.set_camera_info(0.5, core.K.ravel(), core.width, core.height)
    core.set_tool(0.5, True, 420.0, 200.0, 0.9)
    out = core.step(0.51)
    assert out.mode == MODE_TRACKING
    assert out.feature == pytest.approx((420.0, 200.0))


def test_an_invalid_instrument_rejects_the_whole_message():
    core = _core("midpoint")
    core.set_tool(0.0, True, 420.0, 200.0, 0.9)
    assert not core.set_instruments(0.0, [(True, 420.0, 200.0, 0.9), (True, math.nan, 300.0, 0.8)])
    assert not core.set_instruments(0.0, [(True, 420.0, 200.0, 0.9), (True, 120.0, 300.0, 1.5)])
    assert not core.set_instruments(0.0, [(True, 1.0, 1.0, 0.9)] * 3)
    out = core.step(0.01)
    assert out.feature == pytest.approx((420.0, 200.0))      # nothing of the rejected pairs was used


def test_framing_uses_both_instruments_without_the_primary_and_bridges_one_just_lost():
    from lapcam_nodes.core.controller import MODE_TRACKING

    core = _core("fit")
    core.set_tool(0.0, False, math.nan, math.nan, 0.0)           # the primary tracker lost its tool
    assert core.set_instruments(0.0, [(True, 300.0, 20.0, 0.9), (True, 320.0, 460.0, 0.8)])
    out = core.step(0.01)
    assert out.mode == MODE_TRACKING and out.feature == pytest.approx((310.0, 240.0))
    assert out.lam_d > out.lam                                     # spread 0.92 of the height: withdraw
    # the second one just left the view: the tracker reports its last position, unseen
    assert core.set_instruments(0.02, [(True, 300.0, 20.0, 0.9), (False, 320.0, 470.0, 0.8)])
    out = core.step(0.03)
    assert out.mode == MODE_TRACKING and out.lam_d > out.lam and out.feature == pytest.approx((310.0, 245.0))
    # only unseen ones: nothing to frame, and the primary is lost: hold
    assert core.set_instruments(0.04, [(False, 300.0, 20.0, 0.9), (False, 320.0, 470.0, 0.8)])
    assert core.step(0.05).mode != MODE_TRACKING


def test_a_clock_going_back_forgets_the_instruments():
    core = _core("fit")
    assert core.set_instruments(10.0, [(True, 300.0, 20.0, 0.9), (True, 320.0, 460.0, 0.8)])
    core.step(5.0)                                   # a looping bag's /clock
    assert core.inp.instruments == ()


def _inputs(core, t: float, tips=((True, 420.0, 200.0, 0.9), (True, 120.0, 300.0, 0.8)), q=None):
    core.set_joint_state(t, core.kin.joint_names, core.q if q is None else q)
    core.set_camera_info(t, core.K.ravel(), core.width, core.height)
    core.set_tool(t, *tips[0])
    assert core.set_instruments(t, list(tips))


def _track(core, t: float, tips=((True, 420.0, 200.0, 0.9), (True, 120.0, 300.0, 0.8)), direction=None):
    """Cycles 10 ms apart from t with these inputs (and a fresh predictor direction
    (du, dv, dz, strategy) each cycle) until one drives the arm; a target that jumps is first
    held by the veto while the filter brakes the previous motion."""
    from lapcam_nodes.core.controller import MODE_TRACKING

    for k in range(50):
        tk = t + 0.01 * k
        _inputs(core, tk, tips)
        if direction is not None:
            assert core.set_direction(tk, *direction[:3], "predictor", ttl=0.3, strategy=direction[3])
        out = core.step(tk + 0.005)
        if out.mode == MODE_TRACKING:
            return out
    raise AssertionError(f"no tracking cycle: {out.reason}")


def test_the_strategy_in_force_chooses_the_baseline_framing():
    """Mode baseline, framing.by_strategy: a predicted zero direction leaves the view to the
    baseline, framed as its strategy says; a direction that asks for motion still drives;
    without a fresh strategy the parameter's mode frames."""
    core = _core("primary", **{"framing.by_strategy": ["stable_hold=midpoint", "depth_withdrawal=fit"]})
    out = _track(core, 0.0)
    assert (out.source, out.framing, out.feature) == ("baseline", "primary", pytest.approx((420.0, 200.0)))

    out = _track(core, 1.0, direction=(0, 0, 0, "stable_hold#2"))
    assert (out.source, out.framing, out.feature) == ("baseline", "midpoint", pytest.approx((270.0, 250.0)))

    # the fit withdraws to take in both (the arm moves by the commands: q += dt qdot)
    wide = ((True, 40.0, 200.0, 0.9), (True, 600.0, 300.0, 0.8))       # spread 0.875 of the width
    lam0, q, framings = out.lam, core.q.copy(), set()
    for k in range(100):
        tk = 2.0 + 0.01 * k
        _inputs(core, tk, wide, q)
        assert core.set_direction(tk, 0, 0, 0, "predictor", ttl=0.3, strategy="depth_withdrawal")
        out = core.step(tk + 0.005)
        framings.add(out.framing)
        q = q + 0.01 * out.qdot
    assert "fit" in framings and out.lam > lam0 + 0.02, (framings, lam0, out.lam, out.reason)

    out = _track(core, 3.0, direction=(1, 0, 0, "stable_hold"))
    assert out.source == "predictor" and out.framing == ""               # a motion drives

    out = _track(core, 4.0)                                              # no fresh command: the parameter
    assert (out.source, out.framing) == ("baseline", "primary")


def test_a_predicted_zero_holds_the_view_in_predictor_mode():
    from lapcam_nodes.core.controller import MODE_TRACKING

    core = _core("primary", mode="predictor", **{"framing.by_strategy": ["stable_hold=midpoint"]})
    out = _track(core, 0.0, direction=(0, 0, 0, "stable_hold"))
    assert out.mode == MODE_TRACKING and out.source == "predictor"
    assert out.feature_desired == pytest.approx(out.feature)             # f_d = f: the view stays


def test_a_fit_whose_withdrawal_works_against_the_centring_centres_first():
    """The midpoint 10 px below the centre and the tips far apart: withdrawing shifts the view
    against the centring, which the veto holds on; with the tools still, that hold lasted for
    ever (no cycle of 100 tracked). The core then centres at the depth it has, and the fit's
    withdrawal goes on once it may."""
    from lapcam_nodes.core.controller import MODE_TRACKING

    core = _core("fit")
    wide = ((True, 40.0, 200.0, 0.9), (True, 600.0, 300.0, 0.8))
    q, modes, lam0 = core.q.copy(), [], None
    for k in range(100):
        _inputs(core, 0.01 * k, wide, q)
        out = core.step(0.01 * k + 0.005)
        lam0 = out.lam if lam0 is None else lam0
        modes.append(out.mode)
        q = q + 0.01 * out.qdot
    assert modes.count(MODE_TRACKING) >= 90, out.reason
    assert out.lam > lam0 + 0.02                                          # it withdrew
