"""The controller's decision logic around the IBVS-RCM law and the QP filter.

Everything that decides *whether* and *toward what* the scope moves lives here,
ROS-free, so it is tested without DDS: input validation, staleness, the e-stop
latch, the RCM-error fault, arbitration between command sources, and the mapping
of discrete directions to setpoint shifts (Appendix B). The node only feeds it
timestamps and messages and publishes what it returns.

Arbitration, highest first: e-stop (latched) > RCM fault (latched) > voice stop >
cleaning sequence > voice direction > predictor direction > reactive baseline (when
selected) > hold. Stale or invalid input means hold.

Latches are released only by their owner: the e-stop by `reset()` once its input has
been heard released; the voice stop by the surgeon's resume. Priority comes from the
channel a direction arrived on (the node passes it from the topic), never from a field
the sender fills in, and each channel is rate-limited.

Holds decelerate (`_brake`): the last command sent, scaled down by the most the joint
acceleration limit allows per cycle. A scaled command is consistent with the pivot to
first order (J_rcm s x = s J_rcm x); where the state is known the braking QP (the
filter with the scaled command as reference, RCM equality kept) refines it. An instant
zero would break the acceleration limit; the filter's own joint-space ramp is not used
because it can leave the RCM (measured: 2.3 mm in 5 cycles).

Freshness is judged on the time the node passes in; when that time goes backwards
(a wall-clock step, a looping bag's /clock) every input is reset to stale, so old data
never looks fresh, and the controller holds for one staleness window on the new timeline
(resynchronising) and until fresh input arrives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from lapcam_nodes.core.braking import brake_scale
from lapcam_nodes.core.ibvs import IbvsRcmGains, IbvsRcmLaw, rcm_jacobian, rcm_point
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.safety_filter import QpSafetyFilter, SafetyLimits, urdf_joint_limits

MODE_HOLD, MODE_TRACKING, MODE_ESTOP, MODE_CLEANING, MODE_FAULT = range(5)


@dataclass
class ControllerParams:
    """Defaults are the shipped config (config/controller.yaml documents each)."""

    rate_hz: float = 100.0
    mode: str = "baseline"             # "baseline": follow the tool; "predictor": direction commands
    joint_state_timeout: float = 0.1   # s
    image_timeout: float = 0.3         # s, camera_info/image freshness
    tool_timeout: float = 0.3          # s, tool observation freshness
    direction_timeout: float = 0.5     # s, default TTL of a predictor command
    voice_timeout: float = 2.0         # s, default TTL of a voice direction
    min_tool_confidence: float = 0.3
    z_d: float = 0.08                  # m, depth used in J_int when the tracker gives none
    feature_deadband_px: float = 8.0   # baseline: no lateral motion inside this radius
    s_u: float = 40.0                  # px per direction step
    s_v: float = 40.0
    s_z_mm: float = 5.0                # mm of insertion per depth step
    lambda_desired: float = float("nan")  # baseline working depth; NaN = hold the initial one
    rcm_fault_mm: float = 2.0          # motion stops (latched) past this RCM error
    max_direction_rate_hz: float = 200.0  # per channel (predictor, voice): commands closer together
                                          # than 1/rate are a flood: dropped, counted, logged
    cleaning_timeout: float = 1.0      # s: an active cleaning state older than this holds (supervisor silent)
    k_joint: float = 1.0               # 1/s, joint-space servo when restoring a stored pose
    gains: IbvsRcmGains = field(default_factory=IbvsRcmGains)
    limits: SafetyLimits = field(default_factory=SafetyLimits)


def param_defaults() -> dict:
    """Flat ROS-parameter names -> defaults for everything ControllerParams holds
    (gains as k_*, limits as limits.*), as config/controller.yaml names them."""
    d, g, lim = ControllerParams(), IbvsRcmGains(), SafetyLimits()
    out = {k: getattr(d, k) for k in (
        "rate_hz", "mode", "joint_state_timeout", "image_timeout", "tool_timeout", "direction_timeout",
        "voice_timeout", "min_tool_confidence", "z_d", "feature_deadband_px", "s_u", "s_v", "s_z_mm",
        "lambda_desired", "rcm_fault_mm", "max_direction_rate_hz", "cleaning_timeout", "k_joint")}
    out.update(k_f=list(g.k_f), k_rcm=list(g.k_rcm), k_lambda=g.k_lambda, lambda_weight=g.lambda_weight,
               k_joint_limits=g.k_joint_limits, damping=g.damping)
    out.update({"limits.velocity_scale": lim.velocity_scale, "limits.q_margin": lim.q_margin,
                "limits.qddot_max": float(np.max(lim.qddot_max)), "limits.v_tip_max": lim.v_tip_max,
                "limits.lam_min": lim.lam_min, "limits.lam_max": lim.lam_max,
                "limits.lam_dot_max": lim.lam_dot_max, "limits.rcm_tolerance": lim.rcm_tolerance,
                "limits.stop_time_s": 0.08,
                "limits.workspace": [0.0, 0.0, -1.0, 0.07], "limits.qp_solver": lim.qp_solver})
    return out


def params_from_flat(p: dict, urdf_path: str, joint_names) -> ControllerParams:
    """ControllerParams from flat parameters (missing keys take param_defaults())."""
    p = {**param_defaults(), **p}
    if p["mode"] not in ("baseline", "predictor"):
        raise ValueError(f"mode must be 'baseline' or 'predictor', not '{p['mode']}'")
    ws = [float(x) for x in p["limits.workspace"]]
    if len(ws) % 4:
        raise ValueError("limits.workspace must be a flat list of [nx, ny, nz, b] planes")
    gains = IbvsRcmGains(k_f=tuple(p["k_f"]), k_rcm=tuple(p["k_rcm"]), k_lambda=float(p["k_lambda"]),
                         lambda_weight=float(p["lambda_weight"]), k_joint_limits=float(p["k_joint_limits"]),
                         damping=float(p["damping"]))
    qdot_max = None
    if float(p["limits.stop_time_s"]) > 0:
        # every joint can stop within stop_time_s at qddot_max: a bound on any stop (a hold, the
        # arm side's watchdog braking at the same limit)
        _, _, vel = urdf_joint_limits(urdf_path, joint_names)
        qdot_max = np.minimum(p["limits.velocity_scale"] * vel, p["limits.qddot_max"] * float(p["limits.stop_time_s"]))
    limits = SafetyLimits(
        qdot_max=qdot_max,
        velocity_scale=p["limits.velocity_scale"], q_margin=p["limits.q_margin"], qddot_max=p["limits.qddot_max"],
        v_tip_max=p["limits.v_tip_max"], lam_min=p["limits.lam_min"], lam_max=p["limits.lam_max"],
        lam_dot_max=p["limits.lam_dot_max"], workspace=[(ws[i:i + 3], ws[i + 3]) for i in range(0, len(ws), 4)],
        k_rcm=tuple(p["k_rcm"]), rcm_tolerance=p["limits.rcm_tolerance"], urdf_path=str(urdf_path),
        joint_names=tuple(joint_names), qp_solver=str(p["limits.qp_solver"]))
    scalars = {f.name: p[f.name] for f in fields(ControllerParams) if f.name not in ("gains", "limits")}
    return ControllerParams(**scalars, gains=gains, limits=limits)



#: A time this much earlier than the latest one seen counts as the clock going backwards.
CLOCK_BACK_TOLERANCE_S = 1e-3
VOICE, PREDICTOR = "voice", "predictor"


@dataclass
class Direction:
    du: int
    dv: int
    dz: int
    source: str
    received: float                    # node time (s)
    ttl: float
    strategy: str = ""

    def fresh(self, t: float) -> bool:
        return 0.0 <= t - self.received <= self.ttl


@dataclass
class ToolSample:
    visible: bool
    u: float
    v: float
    confidence: float
    depth: float
    received: float


@dataclass
class Output:
    """One cycle's decision: the command actually to send plus what ControllerStatus reports."""

    qdot: np.ndarray
    mode: int
    reason: str
    source: str
    feature: tuple[float, float] = (math.nan, math.nan)
    feature_desired: tuple[float, float] = (math.nan, math.nan)
    lam: float = math.nan
    lam_d: float = math.nan
    rcm_error_mm: float = math.nan
    tip_speed: float = 0.0
    qp_ok: bool = True
    qp_max_violation: float = 0.0
    braking: str = ""                  # how a hold stopped: "at rest", "QP", "scaled"


def penetration_ratio(p_base: np.ndarray, p_tip: np.ndarray, trocar: np.ndarray) -> float:
    """lambda where the shaft passes closest to the trocar (0 at p_i, 1 at the tip)."""
    axis = p_tip - p_base
    return float(np.dot(trocar - p_base, axis) / np.dot(axis, axis))


def _finite(*xs) -> bool:
    return all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in xs)


def _valid_direction(*ds) -> bool:
    return all(isinstance(d, (int, np.integer)) and int(d) in (-1, 0, 1) for d in ds)


def _age_ok(t: float, received: float, timeout: float) -> bool:
    return 0.0 <= t - received <= timeout


class _Hold(Exception):
    """Raised by a step of the cycle that decides to hold; carries the hold's fields."""

    def __init__(self, mode: int, reason: str, emergency: bool = False, **info):
        super().__init__(reason)
        self.mode, self.reason, self.emergency, self.info = mode, reason, emergency, info


class ControllerCore:
    """Feed inputs with `set_*`, call `step(t)` at the control rate."""

    def __init__(self, params: ControllerParams, kinematics: ScopeKinematics, K: np.ndarray,
                 image_size: tuple[int, int], trocar: np.ndarray, scope_length: float,
                 lambda_initial: float):
        self.p = params
        self.kin = kinematics
        self.K = np.asarray(K, dtype=float)
        self.width, self.height = image_size
        self.trocar = np.asarray(trocar, dtype=float)
        self.L = float(scope_length)
        self.n = kinematics.n_joints
        self.law = IbvsRcmLaw(params.gains)
        self.filter = QpSafetyFilter(self.n, params.limits, 1.0 / params.rate_hz)
        self.lambda_home = float(lambda_initial)
        self.lam_d_baseline = (params.lambda_desired if math.isfinite(params.lambda_desired)
                               else self.lambda_home)
        # Depth held by a stream of directions: where the last dz != 0 command left lambda
        # (the law's depth row servoes to it; lambda_d = lambda would let it drift).
        self.lam_hold: float | None = None
        self.q: np.ndarray | None = None
        self.q_received = -math.inf
        self.image_received = -math.inf
        self.tool: ToolSample | None = None
        self.predictor: Direction | None = None
        self.voice: Direction | None = None
        self.voice_stop = False
        self.cleaning_lambda: float | None = None
        self.cleaning_q: np.ndarray | None = None
        self.cleaning_hold = ""
        self.cleaning_state = 0            # the CleaningState being obeyed (reported, for recovery)
        self.cleaning_received: float | None = None  # node time of that state (None: not tracked)
        self.estop = False
        self.estop_released = True         # e-stop input heard released since the last press
        self.reset_refused = ""
        self.fault = ""
        self.t_last = -math.inf
        self.clock_note = ""               # set when time went backwards, until motion resumes
        self.clock_jumps = 0
        self.resync_until = -math.inf
        self.x_prev = np.zeros(self.n + 1)  # the last command sent, [qdot; lam_dot]
        self._a_dt = self.filter._a_max * self.filter.dt
        self._accepted = {VOICE: -math.inf, PREDICTOR: -math.inf}   # time of the last accepted command
        self.dropped = {VOICE: 0, PREDICTOR: 0}
        self.rejections: list[str] = []   # drained by the node into its log

    # ----- inputs -------------------------------------------------------------
    def _reject(self, why: str) -> bool:
        self.rejections.append(why)
        return False

    def _observe_clock(self, t: float) -> None:
        if t < self.t_last - CLOCK_BACK_TOLERANCE_S:
            self.clock_jumps += 1
            self.clock_note = f"clock went back {self.t_last - t:.3f} s: inputs reset to stale"
            self.rejections.append(f"clock: {self.clock_note}")
            # hold for one staleness window on the new timeline, so nothing stamped on the old one
            # (still in a queue) can count as fresh
            self.resync_until = t + max(self.p.joint_state_timeout, self.p.image_timeout, self.p.tool_timeout)
            self.q_received = self.image_received = -math.inf
            self.tool = self.predictor = self.voice = None
            if self.cleaning_received is not None:
                self.cleaning_received = -math.inf
            self.lam_hold = None
            self._accepted = dict.fromkeys(self._accepted, -math.inf)
            self.t_last = t
        else:
            self.t_last = max(self.t_last, t)

    def set_joint_state(self, t: float, names: list[str], q, qdot=None) -> bool:
        """Joint positions (and, optional, the measured velocities). After a gap longer than the
        staleness timeout the arm side's own watchdog has stopped the arm, so the last command
        sent no longer describes its motion: the measured velocity (zero if none) replaces it as
        the start of the next acceleration-limited ramp."""
        self._observe_clock(t)
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,) or not _finite(q):
            return self._reject(f"joint_states rejected: need {self.n} finite positions, got {q.tolist()}")
        lo, hi = self.kin.lower, self.kin.upper
        if np.any(q < lo - 0.05) or np.any(q > hi + 0.05):
            return self._reject("joint_states rejected: position outside the joint range")
        if self.q is None or not _age_ok(t, self.q_received, self.p.joint_state_timeout):
            v = np.asarray(qdot, dtype=float) if qdot is not None else np.zeros(self.n)
            self.x_prev = np.zeros(self.n + 1)
            if v.shape == (self.n,) and _finite(v):
                self.x_prev[: self.n] = v
        self.q, self.q_received = q, t
        return True

    def set_image(self, t: float, width: int, height: int) -> bool:
        self._observe_clock(t)
        if (width, height) != (self.width, self.height):
            return self._reject(f"image rejected: {width}x{height}, expected {self.width}x{self.height}")
        self.image_received = t
        return True

    def set_tool(self, t: float, visible: bool, u: float, v: float, confidence: float,
                 depth: float = math.nan) -> bool:
        self._observe_clock(t)
        if visible:
            if not _finite(u, v, confidence):
                return self._reject("tool observation rejected: non-finite pixel or confidence")
            if not (0.0 <= u <= self.width and 0.0 <= v <= self.height):
                return self._reject(f"tool observation rejected: pixel ({u:.1f}, {v:.1f}) outside the image")
            if not 0.0 <= confidence <= 1.0:
                return self._reject(f"tool observation rejected: confidence {confidence} outside [0, 1]")
            if math.isfinite(depth) and not 0.005 <= depth <= 0.5:
                return self._reject(f"tool observation rejected: depth {depth} m out of range")
        self.tool = ToolSample(bool(visible), float(u), float(v), float(confidence), float(depth), t)
        return True

    def set_direction(self, t: float, du, dv, dz, source: str, ttl: float = 0.0,
                      strategy: str = "") -> bool:
        """``source`` is the channel the command came on (the node passes "voice" for the voice
        topic and "predictor" for the predictor topic); anything but "voice" has predictor priority."""
        self._observe_clock(t)
        channel = VOICE if source == VOICE else PREDICTOR
        if not _valid_direction(du, dv, dz):
            return self._reject(f"direction rejected: ({du}, {dv}, {dz}) not in {{-1, 0, +1}}")
        if not _finite(ttl) or ttl < 0.0 or ttl > 30.0:
            return self._reject(f"direction rejected: ttl {ttl} s")
        if 0.0 <= t - self._accepted[channel] < 1.0 / self.p.max_direction_rate_hz:
            self.dropped[channel] += 1
            return self._reject(f"direction flood: more than {self.p.max_direction_rate_hz:.0f} commands/s "
                                f"on the {channel} channel, dropped ({self.dropped[channel]} so far)")
        self._accepted[channel] = t
        d = Direction(int(du), int(dv), int(dz), source, t,
                      ttl or (self.p.voice_timeout if channel == VOICE else self.p.direction_timeout), strategy)
        if channel == VOICE:
            self.voice = d
        else:
            self.predictor = d
        return True

    def set_voice_stop(self, stop: bool) -> None:
        self.voice_stop = bool(stop)
        if stop:
            self.voice = None

    def set_cleaning(self, lambda_target: float | None, joint_target=None, hold_reason: str = "") -> bool:
        """Obey the lens-cleaning supervisor: servo lambda along the shaft with the view axis
        held, or servo back to a stored joint configuration, or hold (``hold_reason``).
        No target and no hold reason hands control back."""
        if lambda_target is not None and (not _finite(lambda_target) or not 0.0 < lambda_target < 1.0):
            return self._reject(f"cleaning target rejected: lambda {lambda_target}")
        if joint_target is not None and len(joint_target):
            joint_target = np.asarray(joint_target, dtype=float)
            if joint_target.shape != (self.n,) or not _finite(joint_target):
                return self._reject(f"cleaning target rejected: joint target is not {self.n} finite values")
        else:
            joint_target = None
        self.cleaning_lambda, self.cleaning_q, self.cleaning_hold = lambda_target, joint_target, hold_reason
        return True

    def set_cleaning_state(self, state: int, lambda_target: float, joint_target, reason: str,
                           t: float | None = None) -> bool:
        """Map a CleaningState (IDLE=0 ... VERIFYING=5, FAILED=6) onto set_cleaning. With ``t``
        (the node), an active state that is not re-announced within cleaning_timeout holds."""
        if state == 0:
            ok = self.set_cleaning(None)
        elif state == 6:
            ok = self.set_cleaning(None, hold_reason=f"cleaning failed: {reason}")
        else:
            lam = float(lambda_target) if _finite(lambda_target) else None
            joints = list(joint_target) if joint_target is not None else []
            ok = self.set_cleaning(lam, joints or None,
                                   hold_reason="" if lam is not None or joints else f"cleaning: {reason}")
        if ok:
            self.cleaning_state = int(state)
            if t is not None:
                self._observe_clock(t)
                self.cleaning_received = t
        return ok

    def set_estop(self, pressed: bool) -> None:
        """The e-stop input: a press latches; a release only allows a later reset."""
        if pressed:
            self.estop, self.estop_released, self.reset_refused = True, False, ""
        else:
            self.estop_released = True

    def reset(self) -> tuple[bool, str]:
        """Explicit reset: clears the e-stop latch (once its input reads released) and an RCM fault."""
        if self.estop and not self.estop_released:
            self.reset_refused = ("reset refused: the e-stop input still reads pressed "
                                  "(not heard released since the press)")
            return False, f"e-stop {self.reset_refused}"
        was = "e-stop" if self.estop else (f"fault ({self.fault})" if self.fault else "nothing")
        self.estop, self.fault, self.reset_refused = False, "", ""
        return True, f"reset {was}"

    def latches(self) -> dict[str, object]:
        """What holds the arm now, for diagnostics and for restarted nodes to recover from."""
        return {"estop": self.estop, "estop_input_released": self.estop_released, "fault": self.fault,
                "voice_stop": self.voice_stop, "cleaning_state": self.cleaning_state}

    # ----- one control cycle ---------------------------------------------------
    def _brake(self, use_qp: bool, state: dict | None = None) -> tuple[np.ndarray, str]:
        """The braking command (module docstring): zero once at rest."""
        s = brake_scale(self.x_prev[: self.n], self._a_dt)
        if s == 0.0:
            return np.zeros(self.n + 1), "at rest"
        scaled = s * self.x_prev
        if use_qp and state is not None:
            res = self.filter.filter(x_ref=scaled, qdot_prev=self.x_prev[: self.n], **state)
            if res.ok and np.linalg.norm(res.x[: self.n]) <= np.linalg.norm(self.x_prev[: self.n]) + 1e-12:
                return res.x.copy(), "QP"
        return scaled, "scaled"

    def _held(self, h: _Hold, state: dict | None) -> Output:
        use_qp = not h.emergency and state is not None
        x, how = self._brake(use_qp, state)
        self.x_prev = x
        reason = h.reason
        if h.mode == MODE_ESTOP and self.reset_refused:
            reason = f"{reason} ({self.reset_refused})"
        if self.clock_note and h.mode == MODE_HOLD:
            reason = f"{reason} ({self.clock_note})"
        tip = float(np.linalg.norm(self.kin.J_tip @ x[: self.n])) if state is not None else 0.0
        return Output(x[: self.n].copy(), h.mode, reason, "none", tip_speed=tip, braking=how, **h.info)

    def brake_on_error(self, reason: str) -> Output:
        """For a node whose cycle raised, or that is shutting down: brake without the model."""
        x, how = self._brake(use_qp=False)
        self.x_prev = x
        return Output(x[: self.n].copy(), MODE_HOLD, reason, "none", braking=how)

    def warm_up(self, q) -> None:
        """One untimed pass through kinematics, law and filter at q, then the filter's warm
        start is forgotten. Why: first calls load LAPACK paths and allocate BLAS buffers (tens
        of ms, prefaulted when memory is locked); that belongs to start-up, not to the first
        cycle. No state of the controller (inputs, latches, last command) is touched."""
        q = np.asarray(q, dtype=float)
        self.kin.update(q)
        lam = penetration_ratio(self.kin.p_base, self.kin.p_tip, self.trocar)
        p_rcm = rcm_point(self.kin.p_base, self.kin.p_tip, lam)
        centre = np.array([self.width / 2.0, self.height / 2.0])
        for hold_depth in (False, True):
            law = self.law.compute(self.kin, self.K, centre + 30.0, centre, self.p.z_d, lam, lam, self.trocar,
                                   hold_depth=hold_depth)
            J_rcm = rcm_jacobian(self.kin.J_base, self.kin.J_tip, self.kin.p_base, self.kin.p_tip, lam)
            self.filter.filter(np.concatenate([law.qdot, [law.lam_dot]]), q, np.zeros(self.n), lam, J_rcm,
                               p_rcm, self.trocar, self.kin.J_tip, self.kin.p_tip)
        self.filter.reset()

    def step(self, t: float) -> Output:
        self._observe_clock(t)
        state = None
        try:
            self._check_latches()
            self._check_fresh(t)
            state, info = self._pivot_state()
            target = self._arbitrate(t, state["lam"], info)
            return self._track(target, state, info)
        except _Hold as h:
            return self._held(h, state)

    def _check_latches(self) -> None:
        if self.estop:
            raise _Hold(MODE_ESTOP, "e-stop latched: reset required", emergency=True)
        if self.fault:
            raise _Hold(MODE_FAULT, f"fault latched: {self.fault}; reset required", emergency=True)

    def _check_fresh(self, t: float) -> None:
        if t < self.resync_until:
            raise _Hold(MODE_HOLD, "resynchronising")
        if self.q is None or not _age_ok(t, self.q_received, self.p.joint_state_timeout):
            raise _Hold(MODE_HOLD, "joint_states stale")
        if not _age_ok(t, self.image_received, self.p.image_timeout):
            raise _Hold(MODE_HOLD, "image stale")

    def _pivot_state(self) -> tuple[dict, dict]:
        """Kinematics at q, the RCM check (a latched fault past rcm_fault_mm) and the filter's state."""
        self.kin.update(self.q)
        lam = penetration_ratio(self.kin.p_base, self.kin.p_tip, self.trocar)
        p_rcm = rcm_point(self.kin.p_base, self.kin.p_tip, lam)
        rcm_mm = 1000.0 * float(np.linalg.norm(p_rcm - self.trocar))
        if not math.isfinite(rcm_mm) or rcm_mm > self.p.rcm_fault_mm:
            self.fault = f"RCM error {rcm_mm:.2f} mm > {self.p.rcm_fault_mm} mm"
            raise _Hold(MODE_FAULT, self.fault, emergency=True, lam=lam, rcm_error_mm=rcm_mm)
        J_rcm = rcm_jacobian(self.kin.J_base, self.kin.J_tip, self.kin.p_base, self.kin.p_tip, lam)
        state = dict(q=self.q, lam=lam, J_rcm=J_rcm, p_rcm=p_rcm, p_trocar=self.trocar,
                     J_tip=self.kin.J_tip, p_tip=self.kin.p_tip)
        return state, dict(lam=lam, rcm_error_mm=rcm_mm)

    def _arbitrate(self, t: float, lam: float, info: dict) -> dict:
        """The target of this cycle: source, mode, f, f_d, z_d, lambda_d (or a joint reference)."""
        centre = np.array([self.width / 2.0, self.height / 2.0])
        tool_ok = (self.tool is not None and _age_ok(t, self.tool.received, self.p.tool_timeout)
                   and self.tool.visible and self.tool.confidence >= self.p.min_tool_confidence)
        f = np.array([self.tool.u, self.tool.v]) if tool_ok else centre
        z_d = self.tool.depth if tool_ok and math.isfinite(self.tool.depth) else self.p.z_d
        info["feature"] = tuple(f)
        held, self.lam_hold = self.lam_hold, None        # kept only by the direction branch
        target = dict(f=f, z_d=z_d, x_ref=None, hold_depth=False)
        if self.voice_stop:
            raise _Hold(MODE_HOLD, "voice stop: say 'resume'", **info)
        if (self.cleaning_state != 0 and self.cleaning_received is not None
                and not _age_ok(t, self.cleaning_received, self.p.cleaning_timeout)):
            raise _Hold(MODE_CLEANING, "cleaning supervisor silent: holding", **info)
        if self.cleaning_hold:
            raise _Hold(MODE_CLEANING, self.cleaning_hold, **info)
        if self.cleaning_q is not None:
            # Restoring the stored pose: joint-space servo; the filter keeps it on the RCM.
            return dict(target, source="cleaning", mode=MODE_CLEANING, f_d=f, lam_d=lam,
                        x_ref=np.concatenate([self.p.k_joint * (self.cleaning_q - self.q), [0.0]]))
        if self.cleaning_lambda is not None:
            return dict(target, source="cleaning", mode=MODE_CLEANING, f_d=f, lam_d=self.cleaning_lambda)
        cmd = next((d for d in (self.voice, self.predictor) if d is not None and d.fresh(t)), None)
        if cmd is not None:
            # d is camera motion (+u: view moves right), so the feature must move the other way.
            f_d = f - np.array([self.p.s_u * cmd.du, self.p.s_v * cmd.dv])
            if cmd.dz != 0 or held is None:
                lam_d = lam - cmd.dz * self.p.s_z_mm * 1e-3 / self.L
                self.lam_hold = lam
            else:
                lam_d = self.lam_hold = held
            return dict(target, source=cmd.source, mode=MODE_TRACKING, f_d=f_d, lam_d=lam_d, hold_depth=True)
        if self.p.mode == "baseline":
            if not tool_ok:
                why = "tool stale" if self.tool is not None and self.tool.visible else "tool not visible"
                raise _Hold(MODE_HOLD, why, **info)
            f_d = f if np.linalg.norm(f - centre) < self.p.feature_deadband_px else centre
            return dict(target, source="baseline", mode=MODE_TRACKING, f_d=f_d, lam_d=self.lam_d_baseline)
        raise _Hold(MODE_HOLD, "no fresh direction command", **info)

    def _track(self, target: dict, state: dict, info: dict) -> Output:
        """Law (unless the target is a joint reference), filter, and the vetoes on its answer."""
        f, f_d, lam_d, lam = target["f"], target["f_d"], target["lam_d"], state["lam"]
        info = dict(info, feature_desired=tuple(f_d), lam_d=lam_d)
        law, x_ref = None, target["x_ref"]
        if x_ref is None:
            jl = (dict(q=self.q, q_lower=self.kin.lower, q_upper=self.kin.upper)
                  if self.p.gains.k_joint_limits > 0 else {})
            if target["hold_depth"]:
                jl["hold_depth"] = True
            law = self.law.compute(self.kin, self.K, f, f_d, target["z_d"], lam, lam_d, self.trocar, **jl)
            x_ref = np.concatenate([law.qdot, [law.lam_dot]])
        res = self.filter.filter(x_ref=x_ref, qdot_prev=self.x_prev[: self.n], **state)
        if not res.ok:
            # Brake from the last feasible command (scaled: consistent with the pivot), not the
            # filter's joint-space ramp, which dragged the shaft 2.3 mm through the wall in 5 cycles.
            self.x_prev = self._brake(use_qp=False)[0]
            return Output(self.x_prev[: self.n].copy(), MODE_HOLD, f"safety filter: {res.status}", "none",
                          qp_ok=False, qp_max_violation=res.max_violation, braking="scaled", **info)
        qdot = res.x[: self.n]
        if law is not None:
            # Never let the filter's nearest feasible command work against the task (near a
            # joint limit it can: the projection is in joint space): hold instead.
            e_f = np.asarray(f_d) - f
            if np.linalg.norm(e_f) > self.p.feature_deadband_px and float(law.J[:2, : self.n] @ qdot @ e_f) < 0:
                raise _Hold(MODE_HOLD, "safety filter: its command would move the view away from the target",
                            **info)
            if x_ref[-1] * res.x[-1] < 0 and abs(x_ref[-1]) > 0.01 and abs(res.x[-1]) > 0.002:
                raise _Hold(MODE_HOLD, "safety filter: its command would reverse the depth motion", **info)
        self.x_prev = res.x.copy()
        self.clock_note = ""
        return Output(qdot.copy(), target["mode"], "", target["source"],
                      tip_speed=float(np.linalg.norm(self.kin.J_tip @ qdot)), qp_ok=True,
                      qp_max_violation=res.max_violation, **info)
