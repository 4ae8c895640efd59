"""Lens-cleaning supervision: the extraction-watering-wiping sequence as a state machine.

States (values match lapcam_msgs/msg/CleaningState.msg):

    IDLE=0 -> RETRACTING=1 -> WAITING=2 -> REINSERTING=3 -> RESTORING=4 -> VERIFYING=5 -> IDLE
                                                                              |  not recovered
                                                      RETRACTING (attempt+1) <-+  (attempt < max)
                                                      FAILED=6               <-+  (attempt = max)

- IDLE: watches the view-quality level.  SEVERE held for ``trigger_hold_s`` (1.5 s),
  or CONTAMINATED held for ``contamination_hold_s`` (1.0 s; the level itself already
  needs the monitor's persistence window of 0.8-1.2 s of evidence), starts a sequence
  (the time counts from the first SEVERE or CONTAMINATED update); MILD never does
  (smoke usually clears by itself, and withdrawing the scope costs the surgeon the view).
  ``request()`` (voice "clean the lens", a service) starts one at the next update.
  The scope pose and penetration lambda at the start are stored.
- RETRACTING: lambda_target = ``retract_lambda`` (0.75 by default: 76 mm back along the shaft; lambda is the
  ratio of the external part of the shaft, larger = more retracted), with
  ``hold_lateral``: the controller keeps the shaft axis and only moves along it,
  under the RCM.  Reached within ``retract_tolerance`` -> WAITING.
- WAITING: holds there until the cleaning is confirmed (``cleaning_confirmed``:
  the node latches the surgeon's / nurse's confirmation, by voice or service) or
  ``wait_timeout_s`` (10 s, cleaning assumed done, as in the paper's recovery).
- REINSERTING: lambda_target = stored lambda, lateral still held.  Reached within
  ``reinsert_tolerance_m`` (2 mm of shaft, converted with ``scope_length_m``).
- RESTORING: pose_target = stored pose (position within ``restore_pos_tol_m``
  2 mm, orientation within ``restore_ang_tol_deg`` 1 degree), lateral motion
  allowed.
- VERIFYING: holds; the view must be recovered (level CLEAR or MILD,
  continuously for ``verify_s``).  Recovered -> IDLE.  Not recovered within
  ``verify_timeout_s`` -> another attempt (from RETRACTING, same stored pose) while
  attempts < ``max_attempts``, else FAILED.
- FAILED: holds (``hold`` = True, no targets) and asks for the surgeon; only
  ``acknowledge()`` leaves it.  A motion phase that does not reach its target within
  its timeout also ends in FAILED.

Invalid inputs (non-finite t / lambda / pose, a non-unit or zero quaternion, an
unknown level, a non-bool confirmation) never cause a transition.  In an active
state the command is then ``hold`` (no targets: the controller must keep still);
in IDLE nothing is started (and the trigger timer restarts, since "sustained" is
no longer known).  Every transition is logged in ``log`` with its time and reason,
and returned in that update's command (``transition`` = True, ``reason``).

Poses are ``(position xyz [m], quaternion xyzw)`` in one fixed frame (the robot
base), as geometry_msgs uses them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from lapcam_nodes.core.view_quality import CLEAR, CONTAMINATED, MILD, SEVERE
from lapcam_nodes.description import SCOPE_LENGTH

__all__ = [
    "IDLE", "RETRACTING", "WAITING", "REINSERTING", "RESTORING", "VERIFYING", "FAILED",
    "STATE_NAMES",
    "CleaningParams",
    "CleaningCommand",
    "Transition",
    "CleaningSupervisor",
    "quat_angle_deg",
]

#: the states' numbers on the wire (lapcam_msgs/CleaningState; tests/test_msg_constants.py keeps them equal)
IDLE, RETRACTING, WAITING, REINSERTING, RESTORING, VERIFYING, FAILED = range(7)
STATE_NAMES = {IDLE: "IDLE", RETRACTING: "RETRACTING", WAITING: "WAITING", REINSERTING: "REINSERTING",
               RESTORING: "RESTORING", VERIFYING: "VERIFYING", FAILED: "FAILED"}

Pose = tuple[Sequence[float], Sequence[float]]


@dataclass
class CleaningParams:
    trigger_hold_s: float = 1.5        # SEVERE must last this long to start
    contamination_hold_s: float = 1.0  # CONTAMINATED must last this long to start (the monitor's level already
                                       # holds 0.8 s (still view) / 1.2 s (moving) of persistence evidence:
                                       # landing -> start 1.8-2.2 s, within the 2.5 s target)
    retract_lambda: float = 0.75       # penetration ratio to retract to (larger = more out; 0.75 = 76 mm
                                       # back from the home pose, what the ER7 Pro wrist allows there)
    retract_tolerance: float = 0.01    # lambda units
    retract_timeout_s: float = 15.0    # retraction not reached -> FAILED
    wait_timeout_s: float = 10.0       # cleaning assumed done after this long in WAITING
    #: converts the reinsertion tolerance to lambda; the robot's (config/robot.yaml), not a parameter here
    scope_length_m: float = field(default=SCOPE_LENGTH, metadata={"ros": False})
    reinsert_tolerance_m: float = 0.002  # 2 mm of shaft travel
    reinsert_timeout_s: float = 15.0
    restore_pos_tol_m: float = 0.002   # 2 mm
    restore_ang_tol_deg: float = 1.0   # 1 degree
    restore_timeout_s: float = 10.0
    verify_s: float = 2.0              # CLEAR/MILD must hold this long
    verify_timeout_s: float = 6.0      # not recovered within this -> retry or FAILED
    max_attempts: int = 2              # sequences in total before FAILED

    def __post_init__(self) -> None:
        if not (0.0 < self.retract_lambda < 1.0):
            raise ValueError("retract_lambda must be in (0, 1)")
        if self.max_attempts < 1:
            raise ValueError("max_attempts must be >= 1")
        if self.verify_timeout_s < self.verify_s:
            raise ValueError("verify_timeout_s must be >= verify_s")
        for name in ("trigger_hold_s", "contamination_hold_s", "retract_tolerance", "retract_timeout_s", "wait_timeout_s",
                     "scope_length_m", "reinsert_tolerance_m", "reinsert_timeout_s",
                     "restore_pos_tol_m", "restore_ang_tol_deg", "restore_timeout_s", "verify_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")

    @property
    def reinsert_tolerance_lambda(self) -> float:
        return self.reinsert_tolerance_m / self.scope_length_m


@dataclass(frozen=True)
class CleaningCommand:
    state: int
    reason: str
    lambda_target: float | None = None     # penetration to servo to (None: not commanded)
    pose_target: Pose | None = None        # scope pose to servo to (RESTORING, VERIFYING)
    hold_lateral: bool = False             # keep the shaft axis: move only along it
    hold: bool = False                     # keep still (FAILED, invalid inputs)
    transition: bool = False               # this update changed the state
    elapsed: float = 0.0                   # s since the sequence started (0 in IDLE)
    attempt: int = 0                       # 1..max_attempts during a sequence

    @property
    def active(self) -> bool:
        """The supervisor owns the scope (the controller must follow it)."""
        return self.state != IDLE

    @property
    def state_name(self) -> str:
        return STATE_NAMES[self.state]


@dataclass(frozen=True)
class Transition:
    t: float
    from_state: int
    to_state: int
    reason: str

    def __str__(self) -> str:
        return f"t={self.t:.2f} {STATE_NAMES[self.from_state]} -> {STATE_NAMES[self.to_state]}: {self.reason}"


def quat_angle_deg(q1: Sequence[float], q2: Sequence[float]) -> float:
    """Rotation angle between two unit quaternions (any component order, same for both)."""
    a = np.asarray(q1, float)
    b = np.asarray(q2, float)
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    d = min(1.0, abs(float(a @ b)))
    return math.degrees(2.0 * math.acos(d))


def _valid_pose(pose: object) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        pos, quat = pose  # type: ignore[misc]
        p = np.asarray(pos, dtype=float).reshape(-1)
        q = np.asarray(quat, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return None
    n = float(np.linalg.norm(q))
    if not (0.9 < n < 1.1):  # a quaternion far from unit length is a bug upstream
        return None
    return p, q / n


def _finite(x: object) -> float | None:
    if isinstance(x, bool):
        return None
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


class CleaningSupervisor:
    """See the module docstring. ``update`` is called at the supervisor's rate (e.g. 10-30 Hz)."""

    def __init__(self, params: CleaningParams | None = None) -> None:
        self.p = params or CleaningParams()
        self.log: list[Transition] = []
        self.state = IDLE
        self._last_t: float | None = None
        self._reset_sequence()

    # ------------------------------------------------------------------ public
    def request(self, reason: str = "cleaning requested") -> str:
        """Start a cleaning at the next update (voice "clean the lens", a service)."""
        if self.state == IDLE:
            self._requested = reason
            return "accepted: cleaning starts at the next update"
        if self.state == FAILED:
            return "ignored: FAILED, acknowledge() first"
        return f"ignored: already cleaning ({STATE_NAMES[self.state]})"

    def acknowledge(self, t: float | None = None, reason: str = "acknowledged by the surgeon") -> str:
        """Leave FAILED (the surgeon has taken over / fixed the view)."""
        if self.state != FAILED:
            return f"ignored: not FAILED ({STATE_NAMES[self.state]})"
        self._transition(IDLE, reason, t if t is not None else self._last_t)
        self._reset_sequence()
        return "IDLE"

    def recover_failed(self, reason: str, t: float | None = None) -> None:
        """Start in FAILED: a restarted supervisor whose controller still obeys a failed or
        unfinished sequence (its stored pose is lost) holds until acknowledge()."""
        self._fail(reason, t)

    def update(self, t: float, quality_level: object, lam: object, scope_pose: object,
               cleaning_confirmed: object = False) -> CleaningCommand:
        p = self.p
        tv = _finite(t)
        lv = _finite(lam)
        pose = _valid_pose(scope_pose)
        level = quality_level if (isinstance(quality_level, (int, np.integer))
                                  and not isinstance(quality_level, bool)
                                  and int(quality_level) in (CLEAR, MILD, SEVERE, CONTAMINATED)) else None
        confirmed = bool(cleaning_confirmed) if isinstance(cleaning_confirmed, (bool, np.bool_)) else None
        bad = [name for name, v in (("t", tv), ("lambda", lv), ("pose", pose), ("quality level", level),
                                    ("cleaning_confirmed", confirmed)) if v is None]
        if tv is not None and self._last_t is not None and tv < self._last_t:
            bad.append("t (went backwards)")
        if bad:
            self._degraded_since = None
            self._recovered_since = None
            what = ", ".join(bad)
            if self.state == IDLE:
                return CleaningCommand(IDLE, f"invalid input ({what}): not watching")
            return self._cmd(f"invalid input ({what}): holding", hold=True, lambda_target=None,
                             pose_target=None, t=self._last_t)
        assert tv is not None and lv is not None and pose is not None and level is not None
        t = tv
        self._last_t = t
        level = int(level)
        pos, quat = pose
        st = self.state

        if st == IDLE:
            if level in (SEVERE, CONTAMINATED):
                if self._degraded_since is None:
                    self._degraded_since = t
            else:
                self._degraded_since = None
            start = None
            if self._requested is not None:
                start = self._requested
            hold = p.contamination_hold_s if level == CONTAMINATED else p.trigger_hold_s
            if start is None and self._degraded_since is not None and t - self._degraded_since >= hold - 1e-9:
                start = (f"view {'contaminated' if level == CONTAMINATED else 'severely degraded'} "
                         f"for {t - self._degraded_since:.1f} s (>= {hold} s)")
            if start is None:
                why = ("clear" if level == CLEAR else "mild degradation: no withdrawal" if level == MILD
                       else f"degraded for {t - self._degraded_since:.1f} s (< {hold} s)")
                return CleaningCommand(IDLE, f"idle: {why}")
            self._requested = None
            self._stored_lambda = lv
            self._stored_pose = (tuple(float(x) for x in pos), tuple(float(x) for x in quat))
            self._seq_t0 = t
            self._attempt = 1
            self._enter(RETRACTING, f"{start}: retracting to lambda {p.retract_lambda} "
                                    f"(stored lambda {lv:.3f})", t)
            return self._cmd_for_state(t, transition=True)

        if st == RETRACTING:
            if abs(lv - p.retract_lambda) <= p.retract_tolerance or lv >= p.retract_lambda:
                self._enter(WAITING, f"retracted (lambda {lv:.3f}): waiting for the cleaning", t)
            elif t - self._state_t0 > p.retract_timeout_s:
                self._fail(f"retraction not reached in {p.retract_timeout_s} s (lambda {lv:.3f})", t)
        elif st == WAITING:
            if confirmed:
                self._enter(REINSERTING, f"cleaning confirmed: reinserting to lambda {self._stored_lambda:.3f}", t)
            elif t - self._state_t0 >= p.wait_timeout_s - 1e-9:
                self._enter(REINSERTING, f"no confirmation after {p.wait_timeout_s} s (assumed done): "
                                         f"reinserting to lambda {self._stored_lambda:.3f}", t)
        elif st == REINSERTING:
            if abs(lv - self._stored_lambda) <= p.reinsert_tolerance_lambda:
                self._enter(RESTORING, f"reinserted (lambda {lv:.4f}): restoring the stored pose", t)
            elif t - self._state_t0 > p.reinsert_timeout_s:
                self._fail(f"reinsertion not reached in {p.reinsert_timeout_s} s (lambda {lv:.3f})", t)
        elif st == RESTORING:
            dp = float(np.linalg.norm(pos - np.asarray(self._stored_pose[0])))
            da = quat_angle_deg(quat, self._stored_pose[1])
            if dp <= p.restore_pos_tol_m and da <= p.restore_ang_tol_deg:
                self._enter(VERIFYING, f"pose restored ({dp * 1e3:.1f} mm, {da:.2f} deg): verifying the view", t)
            elif t - self._state_t0 > p.restore_timeout_s:
                self._fail(f"pose not restored in {p.restore_timeout_s} s ({dp * 1e3:.1f} mm, {da:.2f} deg)", t)
        elif st == VERIFYING:
            if level in (CLEAR, MILD):
                if self._recovered_since is None:
                    self._recovered_since = t
            else:
                self._recovered_since = None
            if self._recovered_since is not None and t - self._recovered_since >= p.verify_s - 1e-9:
                n = self._attempt
                self._enter(IDLE, f"view recovered for {p.verify_s} s: cleaning done "
                                  f"(attempt {n}, {t - self._seq_t0:.1f} s)", t)
                self._reset_sequence()
                return CleaningCommand(IDLE, self.log[-1].reason, transition=True)
            if t - self._state_t0 >= p.verify_timeout_s - 1e-9:
                if self._attempt < p.max_attempts:
                    self._attempt += 1
                    self._enter(RETRACTING, f"view not recovered in {p.verify_timeout_s} s: "
                                            f"retry {self._attempt}/{p.max_attempts}", t)
                else:
                    self._fail(f"view not recovered after {self._attempt} attempts", t)
        # FAILED: nothing but acknowledge() leaves it
        return self._cmd_for_state(t, transition=self._transitioned)

    # ------------------------------------------------------------------ internals
    def _reset_sequence(self) -> None:
        self._requested: str | None = None
        self._degraded_since: float | None = None
        self._recovered_since: float | None = None
        self._stored_lambda: float | None = None
        self._stored_pose: Pose | None = None
        self._seq_t0: float | None = None
        self._state_t0: float = 0.0
        self._attempt = 0
        self._transitioned = False

    def _transition(self, to: int, reason: str, t: float | None) -> None:
        tt = float("nan") if t is None else t
        self.log.append(Transition(tt, self.state, to, reason))
        self.state = to
        self._state_t0 = tt
        self._transitioned = True

    def _enter(self, to: int, reason: str, t: float) -> None:
        self._recovered_since = None
        self._transition(to, reason, t)

    def _fail(self, reason: str, t: float) -> None:
        self._transition(FAILED, f"{reason}: holding, surgeon needed", t)

    def _cmd(self, reason: str, *, hold: bool = False, lambda_target: float | None = None,
             pose_target: Pose | None = None, hold_lateral: bool = True, transition: bool = False,
             t: float | None = None) -> CleaningCommand:
        elapsed = 0.0 if (self._seq_t0 is None or t is None) else max(0.0, t - self._seq_t0)
        return CleaningCommand(self.state, reason, lambda_target, pose_target, hold_lateral, hold,
                               transition, elapsed, self._attempt)

    def _cmd_for_state(self, t: float, transition: bool) -> CleaningCommand:
        p = self.p
        self._transitioned = False
        st = self.state
        reason = self.log[-1].reason if transition else self._status(t)
        if st == RETRACTING or st == WAITING:
            return self._cmd(reason, lambda_target=p.retract_lambda, transition=transition, t=t)
        if st == REINSERTING:
            return self._cmd(reason, lambda_target=self._stored_lambda, transition=transition, t=t)
        if st == RESTORING:
            return self._cmd(reason, lambda_target=self._stored_lambda, pose_target=self._stored_pose,
                             hold_lateral=False, transition=transition, t=t)
        if st == VERIFYING:
            return self._cmd(reason, lambda_target=self._stored_lambda, pose_target=self._stored_pose,
                             transition=transition, t=t)
        if st == FAILED:
            return self._cmd(reason, hold=True, transition=transition, t=t)
        return CleaningCommand(IDLE, reason, transition=transition)

    def _status(self, t: float) -> str:
        st = self.state
        dt = t - self._state_t0
        if st == RETRACTING:
            return f"retracting to lambda {self.p.retract_lambda} ({dt:.1f} s)"
        if st == WAITING:
            return f"waiting for the cleaning ({dt:.1f} / {self.p.wait_timeout_s} s)"
        if st == REINSERTING:
            return f"reinserting to lambda {self._stored_lambda:.3f} ({dt:.1f} s)"
        if st == RESTORING:
            return f"restoring the stored pose ({dt:.1f} s)"
        if st == VERIFYING:
            return f"verifying the view ({dt:.1f} / {self.p.verify_timeout_s} s)"
        if st == FAILED:
            return f"FAILED ({self.log[-1].reason}); acknowledge() to leave"
        return "idle"
