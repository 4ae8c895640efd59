"""Lens-cleaning supervisor state machine on synthetic timelines."""
from __future__ import annotations

import math

import numpy as np
import pytest

from offline.video import read_rgb_frames

from lapcam_nodes.core.cleaning import (
    FAILED, IDLE, REINSERTING, RESTORING, RETRACTING, VERIFYING, WAITING,
    CleaningCommand, CleaningParams, CleaningSupervisor, quat_angle_deg,
)
from lapcam_nodes.core.view_quality import CLEAR, CONTAMINATED, MILD, SEVERE

DT = 0.05  # 20 Hz supervisor
Q0 = (0.0, 0.0, 0.0, 1.0)
P0 = (0.65, 0.0, 0.10)


def _rotz(deg: float) -> tuple[float, float, float, float]:
    h = math.radians(deg) / 2
    return (0.0, 0.0, math.sin(h), math.cos(h))


class Plant:
    """A crude scope: lambda moves toward its target at 0.05 /s; the pose drifts 5 mm
    and 2 degrees while the shaft is out and is servoed back at 10 mm/s, 5 deg/s."""

    def __init__(self, lam: float = 0.55) -> None:
        self.lam = lam
        self.pos = np.array(P0, float)
        self.yaw = 0.0

    def step(self, cmd: CleaningCommand, dt: float = DT) -> None:
        if cmd.hold:
            return
        if cmd.lambda_target is not None:
            e = cmd.lambda_target - self.lam
            self.lam += float(np.clip(e, -0.05 * dt, 0.05 * dt))
        if cmd.state == WAITING:  # the nurse handles the scope: it drifts
            self.pos = np.array(P0) + np.array([0.005, 0.0, 0.0])
            self.yaw = 2.0
        if cmd.pose_target is not None and not cmd.hold_lateral:
            e = np.asarray(cmd.pose_target[0]) - self.pos
            n = np.linalg.norm(e)
            self.pos += e if n <= 0.01 * dt else e / n * 0.01 * dt
            target_yaw = math.degrees(2 * math.atan2(cmd.pose_target[1][2], cmd.pose_target[1][3]))
            self.yaw += float(np.clip(target_yaw - self.yaw, -5 * dt, 5 * dt))

    @property
    def pose(self):
        return (tuple(self.pos), _rotz(self.yaw))


def run(sup: CleaningSupervisor, plant: Plant, level_fn, t0: float, t1: float,
        confirm_fn=lambda t, cmd: False):
    out = []
    t = t0
    while t < t1 - 1e-9:
        cmd_prev = out[-1][1] if out else None
        conf = confirm_fn(t, cmd_prev)
        cmd = sup.update(t, level_fn(t), plant.lam, plant.pose, conf)
        plant.step(cmd)
        out.append((t, cmd))
        t = round(t + DT, 10)
    return out


def states(out):
    seq = []
    for _, c in out:
        if not seq or seq[-1] != c.state:
            seq.append(c.state)
    return seq


def first_time(out, state):
    return next(t for t, c in out if c.state == state)


# ---------------------------------------------------------------------------- full sequence

def test_full_sequence_with_confirmation() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    cleaned = [False]

    def level(t):
        return CLEAR if (t < 2.0 or cleaned[0]) else CONTAMINATED

    def confirm(t, prev):
        """The nurse confirms 3 s after the scope is out (WAITING)."""
        waits = [tr.t for tr in sup.log if tr.to_state == WAITING]
        if sup.state == WAITING and t - waits[-1] >= 3.0:
            cleaned[0] = True
        return cleaned[0]

    out = run(sup, plant, level, 0.0, 40.0, confirm)
    assert states(out) == [IDLE, RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING, IDLE]
    # trigger after contamination_hold_s (1.0 s) of contamination (from t = 2.0)
    assert first_time(out, RETRACTING) == pytest.approx(3.0, abs=DT + 1e-9)
    by_state = {}
    for t, c in out:
        by_state.setdefault(c.state, []).append(c)
    for c in by_state[RETRACTING] + by_state[WAITING]:
        assert c.lambda_target == pytest.approx(CleaningParams().retract_lambda) and c.hold_lateral and c.pose_target is None
        assert not c.hold
    for c in by_state[REINSERTING]:
        assert c.lambda_target == pytest.approx(0.55) and c.hold_lateral
    for c in by_state[RESTORING]:
        assert c.pose_target[0] == pytest.approx(P0) and not c.hold_lateral
        assert quat_angle_deg(c.pose_target[1], Q0) < 1e-9
    for c in by_state[VERIFYING]:
        assert c.lambda_target == pytest.approx(0.55) and c.hold_lateral
    for c in by_state[IDLE]:
        assert c.lambda_target is None and c.pose_target is None and not c.hold_lateral
    # confirmation, not timeout, ended the wait
    reasons = [str(tr) for tr in sup.log]
    assert len(reasons) == 6
    assert "contaminated for 1.0 s" in reasons[0]
    assert "cleaning confirmed" in reasons[2]
    assert "recovered" in reasons[5]
    waited = first_time(out, REINSERTING) - first_time(out, WAITING)
    assert 2.9 <= waited <= 3.2
    # the final pose is the stored one, within the tolerances
    assert np.linalg.norm(plant.pos - np.array(P0)) <= 0.002
    assert abs(plant.yaw) <= 1.0
    assert abs(plant.lam - 0.55) <= 0.002 / 0.38
    # transitions are flagged and carry the log's reason
    flagged = [c for _, c in out if c.transition]
    assert [c.reason for c in flagged] == [tr.reason for tr in sup.log]
    # elapsed counts from the start of the sequence
    assert by_state[WAITING][0].elapsed > 0 and by_state[VERIFYING][-1].elapsed > by_state[WAITING][-1].elapsed
    assert all(c.attempt == 1 for s in (RETRACTING, VERIFYING) for c in by_state[s])


def test_wait_timeout_when_no_confirmation() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    out = run(sup, plant, lambda t: SEVERE if t < 12 else CLEAR, 0.0, 60.0)
    assert states(out) == [IDLE, RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING, IDLE]
    waited = first_time(out, REINSERTING) - first_time(out, WAITING)
    assert waited == pytest.approx(10.0, abs=DT + 1e-9)
    assert "assumed done" in sup.log[2].reason


def test_confirmation_before_waiting_is_ignored_by_state() -> None:
    """A confirmation during RETRACTING does not skip the retraction."""
    sup, plant = CleaningSupervisor(), Plant()
    out = run(sup, plant, lambda t: SEVERE if t < 20 else CLEAR, 0.0, 30.0,
              confirm_fn=lambda t, prev: True)
    retract = [c for _, c in out if c.state == RETRACTING]
    assert len(retract) > 10  # lambda 0.55 -> 0.75 at 0.05/s takes ~4 s
    assert states(out)[:4] == [IDLE, RETRACTING, WAITING, REINSERTING]
    assert first_time(out, REINSERTING) - first_time(out, WAITING) <= DT + 1e-9


# ---------------------------------------------------------------------------- triggers

def test_mild_never_withdraws() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    out = run(sup, plant, lambda t: MILD, 0.0, 120.0)
    assert {c.state for _, c in out} == {IDLE}
    assert all(c.lambda_target is None for _, c in out)
    assert "mild" in out[-1][1].reason
    assert sup.log == []


def test_mild_interleaved_with_short_severe_never_withdraws() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    # SEVERE 1.4 s, MILD 0.1 s, repeated: never 1.5 s of sustained SEVERE
    out = run(sup, plant, lambda t: SEVERE if (t % 1.5) < 1.4 else MILD, 0.0, 60.0)
    assert {c.state for _, c in out} == {IDLE}


@pytest.mark.parametrize("blip", [0.05, 0.5, 1.0, 1.4])
def test_short_severe_blips_do_not_trigger(blip) -> None:
    sup, plant = CleaningSupervisor(), Plant()
    out = run(sup, plant, lambda t: SEVERE if (t % 5.0) < blip else CLEAR, 0.0, 30.0)
    assert {c.state for _, c in out} == {IDLE}


def test_severe_then_contaminated_counts_as_sustained() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    out = run(sup, plant, lambda t: CLEAR if t < 1 else (SEVERE if t < 1.8 else CONTAMINATED), 0.0, 3.0)
    # degraded since t = 1; CONTAMINATED from 1.8 needs contamination_hold_s (1.0 s) from there on: 2.0
    assert first_time(out, RETRACTING) == pytest.approx(2.0, abs=DT + 1e-9)


def test_contamination_and_severe_fog_have_their_own_holds() -> None:
    p = CleaningParams()
    assert p.contamination_hold_s < p.trigger_hold_s
    for level, hold in ((CONTAMINATED, p.contamination_hold_s), (SEVERE, p.trigger_hold_s)):
        sup, plant = CleaningSupervisor(), Plant()
        out = run(sup, plant, lambda t, lv=level: CLEAR if t < 1 else lv, 0.0, 4.0)
        assert first_time(out, RETRACTING) == pytest.approx(1.0 + hold, abs=DT + 1e-9)


def test_request_starts_on_demand_even_when_clear() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    run(sup, plant, lambda t: CLEAR, 0.0, 1.0)
    assert sup.request("voice: clean the lens").startswith("accepted")
    c = sup.update(1.0, CLEAR, plant.lam, plant.pose, False)
    assert c.state == RETRACTING and c.transition and "voice: clean the lens" in c.reason
    assert c.lambda_target == pytest.approx(CleaningParams().retract_lambda)
    assert sup.request().startswith("ignored: already cleaning")
    out = run(sup, plant, lambda t: CLEAR, 1.05, 40.0)
    assert states(out) == [RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING, IDLE]


# ---------------------------------------------------------------------------- verification

def test_failed_verification_retries_then_fails() -> None:
    p = CleaningParams(max_attempts=2, wait_timeout_s=2.0)
    sup, plant = CleaningSupervisor(p), Plant()
    out = run(sup, plant, lambda t: SEVERE, 0.0, 90.0)
    seq = states(out)
    assert seq == [IDLE, RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING,
                   RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING, FAILED]
    assert "retry 2/2" in sup.log[5].reason
    assert "not recovered after 2 attempts" in sup.log[-1].reason
    assert "surgeon" in sup.log[-1].reason
    failed = [c for _, c in out if c.state == FAILED]
    assert all(c.hold and c.lambda_target is None and c.pose_target is None for c in failed)
    # the stored pose/lambda of the second attempt are the original ones
    reins = [c for _, c in out if c.state == REINSERTING]
    assert {round(c.lambda_target, 6) for c in reins} == {0.55}
    # FAILED stays, even when the view clears, until acknowledged
    for k in range(40):
        c = sup.update(90.0 + k * DT, CLEAR, plant.lam, plant.pose, False)
        assert c.state == FAILED and c.hold
    assert sup.request().startswith("ignored: FAILED")
    assert sup.acknowledge(95.0) == "IDLE"
    c = sup.update(95.05, CLEAR, plant.lam, plant.pose, False)
    assert c.state == IDLE and not c.hold


def test_second_attempt_succeeds() -> None:
    p = CleaningParams(max_attempts=3, wait_timeout_s=1.0)
    sup, plant = CleaningSupervisor(p), Plant()

    def level(t):
        # dirty until the second reinsertion
        n_reins = sum(1 for tr in sup.log if tr.to_state == RESTORING)
        return CLEAR if n_reins >= 2 else CONTAMINATED

    out = run(sup, plant, level, 0.0, 80.0)
    seq = states(out)
    assert seq[-1] == IDLE and seq.count(RETRACTING) == 2 and FAILED not in seq
    attempts = {c.attempt for _, c in out if c.state == VERIFYING}
    assert attempts == {1, 2}


def test_verification_needs_sustained_recovery() -> None:
    """A single clear frame in VERIFYING is not a recovery (verify_s = 2 s)."""
    p = CleaningParams(max_attempts=1, wait_timeout_s=0.5, verify_timeout_s=6.0)
    sup, plant = CleaningSupervisor(p), Plant()
    state = {"tv": None}

    def level(t):
        if sup.state == VERIFYING:
            if state["tv"] is None:
                state["tv"] = t
            return CLEAR if ((t - state["tv"]) % 1.0) < 0.5 else SEVERE
        return SEVERE

    out = run(sup, plant, level, 0.0, 60.0)
    assert states(out)[-1] == FAILED


# ---------------------------------------------------------------------------- motion timeouts

def test_retraction_timeout_fails() -> None:
    sup = CleaningSupervisor(CleaningParams(retract_timeout_s=3.0))
    lam = 0.55
    out = []
    for k in range(200):
        t = k * DT
        c = sup.update(t, SEVERE, lam, (P0, Q0), False)  # the scope never moves
        out.append((t, c))
    assert states(out) == [IDLE, RETRACTING, FAILED]
    assert "retraction not reached" in sup.log[-1].reason


def test_restore_timeout_fails() -> None:
    p = CleaningParams(wait_timeout_s=0.5, restore_timeout_s=2.0)
    sup, plant = CleaningSupervisor(p), Plant()
    orig_step = plant.step

    def step(cmd, dt=DT):
        if cmd.state == RESTORING:
            return  # the arm cannot get back (e.g. a joint limit)
        orig_step(cmd, dt)
    plant.step = step
    out = run(sup, plant, lambda t: SEVERE, 0.0, 40.0)
    assert states(out)[-1] == FAILED
    assert "pose not restored" in sup.log[-1].reason


# ---------------------------------------------------------------------------- invalid inputs

BAD_INPUTS = [
    dict(lam=math.nan),
    dict(lam=math.inf),
    dict(lam=None),
    dict(pose=((math.nan, 0, 0), Q0)),
    dict(pose=(P0, (0, 0, 0, 0))),
    dict(pose=(P0, (0, 0, 0, 2.0))),
    dict(pose=((0, 0), Q0)),
    dict(pose=None),
    dict(pose="pose"),
    dict(level=math.nan),
    dict(level=None),
    dict(level=7),
    dict(level=True),
    dict(level=2.0),
    dict(confirmed=math.nan),
    dict(confirmed="yes"),
    dict(t=math.nan),
]


@pytest.mark.parametrize("bad", BAD_INPUTS, ids=[str(b) for b in BAD_INPUTS])
def test_invalid_inputs_hold_in_active_states(bad) -> None:
    sup, plant = CleaningSupervisor(), Plant()
    run(sup, plant, lambda t: SEVERE, 0.0, 2.0)
    assert sup.state == RETRACTING
    n_log = len(sup.log)
    for k in range(100):  # 5 s of bad input: no transition, hold
        t = 2.0 + k * DT
        args = dict(t=t, level=SEVERE, lam=plant.lam, pose=plant.pose, confirmed=False)
        args.update(bad)
        c = sup.update(args["t"], args["level"], args["lam"], args["pose"], args["confirmed"])
        assert c.state == RETRACTING and c.hold and not c.transition
        assert c.lambda_target is None and c.pose_target is None
        assert "invalid input" in c.reason
    assert len(sup.log) == n_log
    # valid input again: carries on
    c = sup.update(7.0, SEVERE, plant.lam, plant.pose, False)
    assert c.state == RETRACTING and not c.hold and c.lambda_target == pytest.approx(CleaningParams().retract_lambda)


def test_invalid_inputs_in_idle_never_start_and_restart_the_trigger_timer() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    for k in range(28):   # 1.4 s of SEVERE
        assert sup.update(k * DT, SEVERE, plant.lam, plant.pose, False).state == IDLE
    c = sup.update(1.4, SEVERE, math.nan, plant.pose, False)
    assert c.state == IDLE and not c.hold and "invalid" in c.reason
    for k in range(1, 29):  # another 1.4 s: still not 1.5 s sustained since the gap
        assert sup.update(1.4 + k * DT, SEVERE, plant.lam, plant.pose, False).state == IDLE
    c = sup.update(1.4 + 31 * DT, SEVERE, plant.lam, plant.pose, False)
    assert c.state == RETRACTING


def test_time_going_backwards_holds() -> None:
    sup, plant = CleaningSupervisor(), Plant()
    run(sup, plant, lambda t: SEVERE, 0.0, 2.0)
    c = sup.update(1.0, SEVERE, plant.lam, plant.pose, False)
    assert c.hold and c.state == RETRACTING and "backwards" in c.reason


def test_params_validation() -> None:
    with pytest.raises(ValueError):
        CleaningParams(retract_lambda=1.2)
    with pytest.raises(ValueError):
        CleaningParams(max_attempts=0)
    with pytest.raises(ValueError):
        CleaningParams(wait_timeout_s=math.nan)
    with pytest.raises(ValueError):
        CleaningParams(verify_s=5.0, verify_timeout_s=2.0)
    assert CleaningParams().reinsert_tolerance_lambda == pytest.approx(0.002 / 0.38)


def test_state_values_match_the_message() -> None:
    from pathlib import Path
    msg = (Path(__file__).resolve().parents[1] / "msgs" / "msg" / "CleaningState.msg").read_text()
    for name, v in (("IDLE", IDLE), ("RETRACTING", RETRACTING), ("WAITING", WAITING),
                    ("REINSERTING", REINSERTING), ("RESTORING", RESTORING), ("VERIFYING", VERIFYING),
                    ("FAILED", FAILED)):
        assert f"uint8 {name}={v}" in msg
    vq = (Path(__file__).resolve().parents[1] / "msgs" / "msg" / "ViewQuality.msg").read_text()
    for name, v in (("CLEAR", CLEAR), ("MILD", MILD), ("SEVERE", SEVERE), ("CONTAMINATED", CONTAMINATED)):
        assert f"uint8 LEVEL_{name}={v}" in vq


def test_quat_angle() -> None:
    assert quat_angle_deg(Q0, _rotz(1.0)) == pytest.approx(1.0)
    assert quat_angle_deg(Q0, tuple(-x for x in Q0)) == pytest.approx(0.0)  # q and -q
    assert quat_angle_deg(_rotz(10), _rotz(-20)) == pytest.approx(30.0)


# ---------------------------------------------------------------------------- with the real monitor

@pytest.mark.timeout(120)
def test_with_the_view_quality_monitor_on_real_video(realdata) -> None:
    """Real video + a synthetic blood blob -> ViewQualityMonitor -> CleaningSupervisor.
    The blob is wiped off 1 s after the scope is out; the sequence must complete once
    and not trigger again."""
    from test_view_quality import Blob  # tests/ is on sys.path (conftest)

    from lapcam_nodes.core.view_quality import ViewQualityMonitor

    frames, _ = read_rgb_frames(realdata / "cholec_smoke_1000f_256px.mp4")
    frames = frames[303:]
    fps = 1000.0 / 30.0
    blob, mon, sup, plant = Blob(), ViewQualityMonitor(), CleaningSupervisor(), Plant()
    wiped_at = None
    out = []
    for k, f in enumerate(frames):
        t = k / fps
        dirty = k >= 30 and wiped_at is None
        s = mon.update(blob(f) if dirty else f, t)
        if sup.state == WAITING and wiped_at is None:
            if t - sup.log[-1].t >= 1.0:
                wiped_at = t
        c = sup.update(t, s.level, plant.lam, plant.pose, wiped_at is not None)
        for _ in range(4):  # a faster scope here: 0.2 /s
            plant.step(c, 1.0 / fps)
        out.append((t, c))
    assert states(out) == [IDLE, RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING, IDLE], \
        [str(tr) for tr in sup.log]
    assert "contaminated" in sup.log[0].reason
    # contamination flagged ~0.8 s after the blob appears, then 1.5 s trigger hold
    assert 30 / fps + 2.0 <= sup.log[0].t <= 30 / fps + 2.6
    assert "cleaning confirmed" in sup.log[2].reason


@pytest.mark.timeout(120)
def test_graded_response_reports_small_and_cleans_large_contamination(realdata) -> None:
    """LensCleaningCore on a real frame held still: a blob over ~8 % of the view is reported
    (coverage, reason) but starts nothing; one over ~25 % starts the sequence within 2.5 s
    of landing (the cleaning targets of issue 15)."""
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.core.lens_cleaning import LensCleaningCore
    from lapcam_nodes.core.params import ros_params, resolve_path

    robot = ros_params(resolve_path("config/robot.yaml"))
    frames, _ = read_rgb_frames(realdata / "cholec_smoke_1000f_256px.mp4", limit=601)
    base = frames[600].astype(np.float32)
    q = np.array(robot["initial_joint_positions"], float)
    fps = 1000.0 / 30.0
    yy, xx = np.mgrid[:256, :256]
    for area, expect_clean in ((0.08, False), (0.25, True)):
        rng = np.random.default_rng(2)
        core = LensCleaningCore(CleaningParams(), ScopeKinematics(robot["urdf_path"], robot["joint_names"]),
                                robot["trocar_xyz"])
        r = np.sqrt(area * 256 * 256 / np.pi)
        alpha = np.clip((r - np.hypot(xx - 140, yy - 120)) / 6 + 0.5, 0, 1)[..., None]
        t_on, started, out = 3.0, None, None
        for k in range(int(6.5 * fps)):
            t = k / fps
            img = base + rng.normal(0, 1.5, base.shape)
            if t >= t_on:
                img = img * (1 - alpha) + (np.array([140, 35, 40]) + rng.normal(0, 1.5, base.shape)) * alpha
            core.observe(np.clip(img, 0, 255).astype(np.uint8), t)
            out = core.update(t, q)
            if out.state != IDLE and started is None:
                started = t
                break
        if expect_clean:
            assert started is not None and started - t_on <= 2.5, started
            assert "contaminated" in core.sup.log[0].reason
        else:
            assert started is None
            assert core.reported and core.coverage < core.monitor.p.tau_cont
            assert "lens contamination" in core.contamination_report and "clean the lens" in out.reason
