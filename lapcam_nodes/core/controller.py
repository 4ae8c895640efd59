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

One cycle (`step`) is a short sequence of named steps, each testable alone: `check_latches`,
`check_fresh`, `pivot_state` (kinematics once, lambda, the RCM point and Jacobian, the RCM
fault), `arbitrate` (a pure function of the inputs: the target or why to hold), `reference`
(the law), the filter, `veto`; holds brake (`_held`). With ``command_interface: position`` the
core also integrates the positions to send (`Output.q_cmd`).

Freshness is judged on the time the node passes in; when that time goes backwards
(a wall-clock step, a looping bag's /clock) every input is reset to stale, so old data
never looks fresh, and the controller holds for one staleness window on the new timeline
(resynchronising) and until fresh input arrives.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from lapcam_nodes.core.braking import brake_scale
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.ibvs import IbvsRcmGains, IbvsRcmLaw, rcm_point  # noqa: F401 (rcm_point re-exported)
from lapcam_nodes.core.instruments import FramingParams, framing_target
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.params import flat_defaults, from_flat, resolve_path
from lapcam_nodes.core.safety_filter import QpSafetyFilter, SafetyLimits
from lapcam_nodes.description import DEFAULT_URDF

MODE_HOLD, MODE_TRACKING, MODE_ESTOP, MODE_CLEANING, MODE_FAULT = range(5)
COMMAND_INTERFACES = ("velocity", "position")
_NOT_A_PARAMETER = {"ros": False}
#: Flat ROS names: ControllerParams' own fields as named, the gains at the top level (k_f, ...),
#: the limits under this prefix (limits.v_tip_max, ...), as config/controller.yaml has them.
LIMITS_PREFIX = "limits."
FRAMING_PREFIX = "framing."


@dataclass
class ControllerParams:
    """The controller core's settings. Every default is the shipped value (config/controller.yaml
    documents each); `controller_param_defaults()` lists them under their ROS names."""

    rate_hz: float = 100.0
    mode: str = "baseline"             # "baseline": follow the tool; "predictor": direction commands
    command_interface: str = "velocity"  # "velocity": joint velocities; "position": integrated positions
    joint_state_timeout: float = 0.1   # s
    image_timeout: float = 0.3         # s, camera_info/image freshness
    tool_timeout: float = 0.3          # s, tool observation freshness
    direction_timeout: float = 0.5     # s, default TTL of a predictor command
    voice_timeout: float = 2.0         # s, default TTL of a voice direction
    min_tool_confidence: float = 0.3
    z_d: float = 0.08                  # m, depth used in J_int when the tracker gives none
    feature_deadband_px: float = 8.0   # baseline: no lateral motion inside this radius
    predictor_keep_in: float = 0.6     # baseline: a predictor direction drives only while the tool is
                                       # inside this share of the half-image (>= 1: anywhere)
    lost_withdraw_s: float = 1.0       # baseline: tool reported unseen this long, scope deeper than the
                                       # working depth: withdraw to it (0: hold instead)
    s_u: float = 40.0                  # px per direction step
    s_v: float = 40.0
    s_z_mm: float = 5.0                # mm of insertion per depth step
    depth_ramp_s: float = 0.3          # s: a command's depth push ramps in and out over this (0: at once)
    lambda_desired: float = float("nan")  # baseline working depth; NaN = hold the initial one
    rcm_fault_mm: float = 2.0          # motion stops (latched) past this RCM error
    max_direction_rate_hz: float = 200.0  # per channel (predictor, voice): commands closer together
                                          # than 1/rate are a flood: dropped, counted, logged
    cleaning_timeout: float = 1.0      # s: an active cleaning state older than this holds (supervisor silent)
    k_joint: float = 1.0               # 1/s, joint-space servo when restoring a stored pose
    gains: IbvsRcmGains = field(default_factory=IbvsRcmGains, metadata=_NOT_A_PARAMETER)
    limits: SafetyLimits = field(default_factory=SafetyLimits, metadata=_NOT_A_PARAMETER)
    framing: FramingParams = field(default_factory=FramingParams, metadata=_NOT_A_PARAMETER)

    def __post_init__(self):
        if self.mode not in ("baseline", "predictor"):
            raise ValueError(f"mode must be 'baseline' or 'predictor', not {self.mode!r}")
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(f"command_interface must be one of {COMMAND_INTERFACES}, not {self.command_interface!r}")
        # One K_rcm: the filter's RCM equality uses the law's gain (one parameter, k_rcm).
        self.limits.k_rcm = tuple(float(k) for k in self.gains.k_rcm)

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], urdf_path=DEFAULT_URDF, joint_names=None,
                  strict: bool = False) -> "ControllerParams":
        """From flat ROS parameters (missing names keep their default). Joint limits come from
        ``urdf_path`` / ``joint_names`` (config/robot.yaml). A name under ``limits.`` that is no
        limit is an error; with ``strict`` any name that is no controller parameter is one."""
        names = controller_param_defaults()
        unknown = sorted(k for k in flat if k not in names and (strict or k.startswith(LIMITS_PREFIX)))
        if unknown:
            raise ValueError(f"unknown controller parameter(s): {', '.join(unknown)}")

        def section(c, prefix=""):
            own = flat_defaults(c, prefix)
            return from_flat(c, {k: v for k, v in flat.items() if k in own}, prefix)

        limits = dataclasses.replace(section(SafetyLimits, LIMITS_PREFIX), urdf_path=str(resolve_path(urdf_path)),
                                     joint_names=tuple(joint_names) if joint_names is not None else None,
                                     q_lower=None, q_upper=None, qdot_max=None)
        return dataclasses.replace(section(cls), gains=section(IbvsRcmGains), limits=limits,
                                   framing=section(FramingParams, FRAMING_PREFIX))


def controller_param_defaults() -> dict[str, Any]:
    """``{ROS name: default}`` of every controller core parameter (the one source of defaults)."""
    return {**flat_defaults(ControllerParams), **flat_defaults(IbvsRcmGains),
            **flat_defaults(SafetyLimits, LIMITS_PREFIX), **flat_defaults(FramingParams, FRAMING_PREFIX)}


def controller_from_params(params: ControllerParams | Mapping[str, Any], robot: Mapping[str, Any],
                           camera: CameraModel) -> "ControllerCore":
    """THE way to build the controller core (the node, the in-process loop and the simulator's
    expert all call it): ``params`` as flat ROS parameters (config/controller.yaml names) or
    ready ControllerParams, ``robot`` the config/robot.yaml parameters, ``camera`` the
    configured camera model (config/camera.yaml; a valid CameraInfo replaces it at run time)."""
    if not isinstance(params, ControllerParams):
        params = ControllerParams.from_flat(params, robot["urdf_path"], robot["joint_names"])
    kin = ScopeKinematics(resolve_path(robot["urdf_path"]), robot["joint_names"],
                          robot.get("scope_base_frame", "scope_base"), robot.get("scope_tip_frame", "scope_tip"),
                          robot.get("camera_frame", "camera_optical"))
    return ControllerCore(params, kin, camera, None, np.asarray(robot["trocar_xyz"], dtype=float),
                          float(robot["scope_length"]), float(robot["lambda_initial"]))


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
    droll: int | None = None           # roll axis: None = not given (roll left free)

    def fresh(self, t: float) -> bool:
        return 0.0 <= t - self.received <= self.ttl

    @property
    def is_zero(self) -> bool:
        """No motion asked for (a roll hold, droll = 0, asks for none either)."""
        return self.du == 0 and self.dv == 0 and self.dz == 0 and not self.droll


@dataclass
class ToolSample:
    visible: bool
    u: float
    v: float
    confidence: float
    depth: float
    received: float


@dataclass
class Inputs:
    """What the cycle decides from besides the pivot state: the latest accepted inputs and the
    operator's holds. The core's setters write it; `arbitrate` only reads it."""

    tool: ToolSample | None = None
    instruments: tuple[ToolSample, ...] = ()   # both tools (tool_tracker's InstrumentArray), for framing
    predictor: Direction | None = None
    voice: Direction | None = None
    voice_stop: bool = False
    cleaning_lambda: float | None = None
    cleaning_q: np.ndarray | None = None
    cleaning_hold: str = ""
    cleaning_state: int = 0                  # the CleaningState being obeyed (reported, for recovery)
    cleaning_received: float | None = None   # node time of that state (None: not tracked)
    lam_hold: float | None = None            # depth held by a stream of directions (see arbitrate)
    lam_chosen: float | None = None          # where the last direction command left the depth: the baseline holds it
    tool_seen: float = -math.inf             # when the tool was last usable (visible, confident)


@dataclass
class Target:
    """Arbitration's answer: who drives and toward what (pixels, penetration ratio), or a joint
    reference ``x_ref`` (restoring a stored pose)."""

    source: str
    mode: int
    f: np.ndarray                      # (2,) the feature (the tool tip, or the principal point)
    f_d: np.ndarray                    # (2,) where it should go
    z_d: float                         # m, depth in J_int
    lam_d: float
    lam_hold: float | None = None      # the held depth to carry into the next cycle
    depth_step: float = 0.0            # a command's dz as lam_d - lam (-dz s_z / L; 0: none)
    hold_depth: bool = False           # the law's depth row (direction commands)
    droll: int | None = None           # the law's roll row (a command with a roll axis)
    x_ref: np.ndarray | None = None
    framing: str = ""                  # the baseline's framing mode this cycle (FramingParams.mode_for)
    forget_chosen: bool = False        # the depth a direction command chose is given up (lost tool)


@dataclass
class Hold:
    """A decision not to move: the mode and reason reported, and whether to brake without the
    model (e-stop, RCM fault)."""

    mode: int
    reason: str
    emergency: bool = False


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
    q_cmd: np.ndarray | None = None    # position interface: the joint positions to send (None: send nothing)
    framing: str = ""                  # the baseline's framing mode when the baseline drives


def penetration_ratio(p_base: np.ndarray, p_tip: np.ndarray, trocar: np.ndarray) -> float:
    """lambda where the shaft passes closest to the trocar (0 at p_i, 1 at the tip)."""
    axis = p_tip - p_base
    return float(np.dot(trocar - p_base, axis) / np.dot(axis, axis))


def _finite(*xs) -> bool:
    return all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in xs)


def _valid_direction(*ds) -> bool:
    return all(isinstance(d, (int, np.integer)) and int(d) in (-1, 0, 1) for d in ds)


def _taken(arrived: float, stamp: float | None) -> float:
    """When an observation was made: its capture stamp, never later than its arrival (a stamp in
    the future, or none (zero), counts as the arrival time)."""
    if stamp is None or not (math.isfinite(stamp) and stamp > 0.0):
        return arrived
    return min(arrived, stamp)


def _age_ok(t: float, received: float, timeout: float) -> bool:
    return 0.0 <= t - received <= timeout


def tool_usable(tool: ToolSample | None, t: float, p: ControllerParams) -> bool:
    return (tool is not None and _age_ok(t, tool.received, p.tool_timeout) and tool.visible
            and tool.confidence >= p.min_tool_confidence)


def framing_tips(instruments: tuple[ToolSample, ...], t: float, p: ControllerParams) -> list[tuple[float, float]]:
    """The instruments' tips to frame: the usable ones, and beside at least one of those an
    instrument the tracker still reports at its last position (unseen for less than its
    lost_s: it may have just left the view, which is when the fit must keep withdrawing)."""
    seen = [(s.u, s.v) for s in instruments if tool_usable(s, t, p)]
    if not seen:
        return []
    return seen + [(s.u, s.v) for s in instruments if not s.visible and _age_ok(t, s.received, p.tool_timeout)]


def outside_keep_in(f: np.ndarray, principal_point: np.ndarray, image_size: tuple[int, int],
                    keep_in: float) -> bool:
    """Whether the feature is beyond ``keep_in`` of the half-image from the principal point (the
    larger of the two axes' shares). In mode baseline a predictor direction waits there: a
    predictor that moves the view the wrong way would otherwise push the tool out of it, while
    the reactive centring that would bring it back is outranked."""
    w, h = image_size
    share = max(abs(f[0] - principal_point[0]) / (0.5 * w), abs(f[1] - principal_point[1]) / (0.5 * h))
    return share > keep_in


def arbitrate(t: float, lam: float, q: np.ndarray, inp: Inputs, p: ControllerParams,
              principal_point: np.ndarray, scope_length: float, lambda_baseline: float,
              image_size: tuple[int, int]) -> Target | Hold:
    """The target of this cycle, or why to hold, from the inputs alone (a pure function).

    Order, highest first (the latches, e-stop and RCM fault, come before): voice stop >
    cleaning sequence > voice direction > predictor direction > reactive baseline (mode
    "baseline") > hold. A direction is camera motion (+du: the view moves right), so the
    feature's setpoint moves the other way; its depth is held where the last dz != 0 command
    left it (``lam_hold``; lambda_d = lambda would let it drift). The baseline centres the
    tool on the principal point and holds the depth at ``lambda_baseline``, or where the last
    direction command left it (``lam_chosen``: a "zoom in" stays in, and a predicted approach
    is not pulled back between two predictions); with framing
    "midpoint" or "fit" and both instruments usable it centres their midpoint instead, and
    "fit" sets the depth so that both stay in view (`instruments.framing_target`). In mode
    "baseline" a fresh predictor direction drives only when it asks for motion; a predicted
    zero leaves the view to the baseline, and the strategy it names chooses the baseline's
    framing (``framing.by_strategy``; the strategy in force is that of the fresh predictor
    command, whatever its direction); so does a tracked tool outside ``predictor_keep_in`` of
    the half-image (`outside_keep_in`): the baseline brings it back before the predictor may
    move the view again (a voice command is the surgeon's and is not limited). A tool that the
    tracker (fresh) has reported unseen for ``lost_withdraw_s`` while the scope is deeper than
    the configured working depth makes the baseline withdraw to that depth, laterally still,
    and forget the chosen depth: a close view that lost the tool widens until the tool is back
    (withdrawing only; otherwise, and on a stale tracker, it holds)."""
    tool_ok = tool_usable(inp.tool, t, p)
    tool = inp.tool
    f = np.array([tool.u, tool.v]) if tool_ok else principal_point
    z_d = tool.depth if tool_ok and math.isfinite(tool.depth) else p.z_d
    if inp.voice_stop:
        return Hold(MODE_HOLD, "voice stop: say 'resume'")
    if (inp.cleaning_state != 0 and inp.cleaning_received is not None
            and not _age_ok(t, inp.cleaning_received, p.cleaning_timeout)):
        return Hold(MODE_CLEANING, "cleaning supervisor silent: holding")
    if inp.cleaning_hold:
        return Hold(MODE_CLEANING, inp.cleaning_hold)
    if inp.cleaning_q is not None:
        # Restoring the stored pose: joint-space servo; the filter keeps it on the RCM.
        x_ref = np.empty(len(q) + 1)
        np.multiply(p.k_joint, inp.cleaning_q - q, out=x_ref[:-1])
        x_ref[-1] = 0.0
        return Target("cleaning", MODE_CLEANING, f, f, z_d, lam, x_ref=x_ref)
    if inp.cleaning_lambda is not None:
        return Target("cleaning", MODE_CLEANING, f, f, z_d, inp.cleaning_lambda)
    cmd = inp.voice if inp.voice is not None and inp.voice.fresh(t) else None
    strategy = ""
    if cmd is None and inp.predictor is not None and inp.predictor.fresh(t):
        strategy = inp.predictor.strategy
        # baseline mode: a predicted zero direction leaves the view to the reactive baseline,
        # framed as its strategy says; in predictor mode it holds the view still
        if p.mode != "baseline" or not (inp.predictor.is_zero or (
                tool_ok and outside_keep_in(f, principal_point, image_size, p.predictor_keep_in))):
            cmd = inp.predictor
    if cmd is not None:
        f_d = np.array([f[0] - p.s_u * cmd.du, f[1] - p.s_v * cmd.dv])
        step = -cmd.dz * p.s_z_mm * 1e-3 / scope_length
        if cmd.dz != 0 or inp.lam_hold is None:
            lam_d, lam_hold = lam + step, lam
        else:
            lam_d = lam_hold = inp.lam_hold
        return Target(cmd.source, MODE_TRACKING, f, f_d, z_d, lam_d, lam_hold=lam_hold, depth_step=step,
                      hold_depth=True, droll=cmd.droll)
    if p.mode == "baseline":
        framing = p.framing.mode_for(strategy)
        tips = framing_tips(inp.instruments, t, p) if framing != "primary" else []
        lam_d = lambda_baseline if inp.lam_chosen is None else inp.lam_chosen
        if tips:
            cu, cv = tips[0] if len(tips) == 1 else ((tips[0][0] + tips[1][0]) / 2.0, (tips[0][1] + tips[1][1]) / 2.0)
            centred = math.hypot(cu - principal_point[0], cv - principal_point[1]) < p.feature_deadband_px
            f, lam_d = framing_target(tips, image_size, lam, lam_d, scope_length, p.framing, centred, framing)
        elif not tool_ok:
            if (p.lost_withdraw_s > 0 and tool is not None and not tool.visible
                    and _age_ok(t, tool.received, p.tool_timeout) and t - inp.tool_seen >= p.lost_withdraw_s
                    and lambda_baseline > lam + 1e-6):      # lam grows as the scope withdraws
                return Target("baseline", MODE_TRACKING, principal_point, principal_point, z_d, lambda_baseline,
                              framing="lost: withdraw", forget_chosen=True)
            return Hold(MODE_HOLD, "tool stale" if tool is not None and tool.visible else "tool not visible")
        else:                                           # the primary tool (every mode without instruments)
            centred = math.hypot(f[0] - principal_point[0], f[1] - principal_point[1]) < p.feature_deadband_px
        f_d = f if centred else principal_point
        return Target("baseline", MODE_TRACKING, f, f_d, z_d, lam_d, framing=framing)
    return Hold(MODE_HOLD, "no fresh direction command")


class ControllerCore:
    """Feed inputs with `set_*`, call `step(t)` at the control rate.

    ``camera``: the configured CameraModel (or a 3x3 K with ``image_size``); a valid
    CameraInfo (`set_camera_info`) replaces it. The centring target is its principal point."""

    def __init__(self, params: ControllerParams, kinematics: ScopeKinematics, camera: CameraModel | np.ndarray,
                 image_size: tuple[int, int] | None, trocar: np.ndarray, scope_length: float,
                 lambda_initial: float):
        self.p = params
        self.kin = kinematics
        if not isinstance(camera, CameraModel):
            if image_size is None:
                raise ValueError("a K without image_size: pass a CameraModel or both")
            camera = CameraModel.from_camera_info(np.asarray(camera, dtype=float).ravel(), *image_size)
        elif image_size is not None and tuple(image_size) != (camera.width, camera.height):
            raise ValueError(f"image_size {image_size} is not the camera's {camera.width}x{camera.height}")
        self.width, self.height = camera.width, camera.height   # the images' size (fixed)
        self._use_camera(camera, "configured camera model (config/camera.yaml)")
        self.trocar = np.asarray(trocar, dtype=float)
        self.L = float(scope_length)
        self.n = kinematics.n_joints
        self.dt = 1.0 / params.rate_hz
        self.law = IbvsRcmLaw(params.gains)
        # The filter's "nearest" is measured as the law's minimum norm measures (lambda_weight: the
        # cost of sliding lambda). With unit weights, a filter capped by the joint speed limit made
        # lambda carry the RCM rows and reversed the law's depth motion: the veto then held for good
        # (measured: a tool 150 px off-centre on kinematics never centred).
        w = np.ones(self.n + 1)
        w[-1] = params.gains.lambda_weight ** 2
        self.filter = QpSafetyFilter(self.n, params.limits, self.dt, weights=w)
        self.lambda_home = float(lambda_initial)
        self.lam_d_baseline = (params.lambda_desired if math.isfinite(params.lambda_desired)
                               else self.lambda_home)
        self.inp = Inputs()
        self.q: np.ndarray | None = None
        self.q_received = -math.inf
        self.image_received = -math.inf
        self.estop = False
        self.estop_released = True         # e-stop input heard released since the last press
        self.reset_refused = ""
        self.fault = ""
        self.t_last = -math.inf
        self.clock_note = ""               # set when time went backwards, until motion resumes
        self.clock_jumps = 0
        self.resync_until = -math.inf
        self.x_prev = np.zeros(self.n + 1)  # the last command sent, [qdot; lam_dot]
        self.q_cmd: np.ndarray | None = None  # position interface: the last position sent
        self._a_dt = self.filter._a_max * self.filter.dt
        self._accepted = {VOICE: -math.inf, PREDICTOR: -math.inf}   # time of the last accepted command
        self.dropped = {VOICE: 0, PREDICTOR: 0}
        self.rejections: list[str] = []   # drained by the node into its log (warnings)
        self.notes: list[str] = [f"camera: {self.camera_source}"]   # drained by the node (info)
        self._rcm_J = np.empty((3, self.n + 1))
        self._q_min, self._q_max = kinematics.lower - 0.05, kinematics.upper + 0.05
        self._q_min_l, self._q_max_l = self._q_min.tolist(), self._q_max.tolist()
        self._x_ref = np.empty(self.n + 1)
        self._depth_push = 0.0             # a command's ramped lam_d - lam (depth_ramp_s, `_ramp_depth`)
        # its change per cycle: one depth step per depth_ramp_s (inf: the whole step at once)
        self._push_rate = (self.dt * params.s_z_mm * 1e-3 / (self.L * params.depth_ramp_s)
                           if params.depth_ramp_s > 0 else math.inf)

    # ----- inputs (the names tests and the node read) --------------------------------------
    tool = property(lambda self: self.inp.tool)
    voice = property(lambda self: self.inp.voice)
    predictor = property(lambda self: self.inp.predictor)
    voice_stop = property(lambda self: self.inp.voice_stop)
    cleaning_state = property(lambda self: self.inp.cleaning_state)

    def _use_camera(self, camera: CameraModel, source: str) -> None:
        self.camera, self.camera_source = camera, source
        self.K = camera.K
        self._K_flat = self.K.ravel()
        self._K_list = self._K_flat.tolist()
        self.principal_point = camera.principal_point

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
            inp = self.inp
            inp.tool = inp.predictor = inp.voice = None
            inp.instruments = ()
            if inp.cleaning_received is not None:
                inp.cleaning_received = -math.inf
            inp.lam_hold = inp.lam_chosen = None
            inp.tool_seen = -math.inf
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
        ql = q.tolist()
        if q.shape != (self.n,) or not math.isfinite(sum(ql)):
            return self._reject(f"joint_states rejected: need {self.n} finite positions, got {ql}")
        if min(map(float.__sub__, ql, self._q_min_l)) < 0.0 or min(map(float.__sub__, self._q_max_l, ql)) < 0.0:
            return self._reject("joint_states rejected: position outside the joint range")
        if self.q is None or not _age_ok(t, self.q_received, self.p.joint_state_timeout):
            v = np.asarray(qdot, dtype=float) if qdot is not None else np.zeros(self.n)
            self.x_prev = np.zeros(self.n + 1)
            if v.shape == (self.n,) and _finite(v):
                self.x_prev[: self.n] = v
            self.q_cmd = None          # position interface: restart from the measured pose
        self.q, self.q_received = q, t
        return True

    def set_image(self, t: float, width: int, height: int, stamp: float | None = None) -> bool:
        """A frame (or its CameraInfo) arrived at ``t``: the image freshness, from its capture
        ``stamp`` where one is given (a frame delayed in a queue is as old as its stamp)."""
        self._observe_clock(t)
        if (width, height) != (self.width, self.height):
            return self._reject(f"image rejected: {width}x{height}, expected {self.width}x{self.height}")
        self.image_received = _taken(t, stamp)
        return True

    def set_camera_info(self, t: float, k, width: int, height: int, stamp: float | None = None) -> bool:
        """A CameraInfo: its K (focal lengths, principal point) replaces the camera in force when
        it is valid and of the images' size. A size other than the images' is rejected (and
        does not count as a fresh frame); a K without focal lengths (an uncalibrated driver's
        zeros) is rejected, the frame still counts, and the camera in force stays."""
        if not self.set_image(t, width, height, stamp):
            self.rejections[-1] = (f"camera_info rejected: {width}x{height}, but the images are "
                                   f"{self.width}x{self.height} (config/camera.yaml width, height)")
            return False
        try:
            kk = np.asarray(k, dtype=float).ravel()
            if kk.tolist() == self._K_list:
                return True                       # the camera in force (every frame re-sends it)
            if kk.shape != (9,) or not _finite(kk):
                raise ValueError(f"K is not 9 finite numbers: {kk.tolist()}")
            cam = CameraModel.from_camera_info(kk, width, height)
        except ValueError as e:
            return self._reject(f"camera_info rejected: {e}; keeping the {self.camera_source}")
        if not np.array_equal(cam.K, self.K):
            self._use_camera(cam, f"CameraInfo K (fx {cam.fx:.2f}, fy {cam.fy:.2f}, "
                                  f"cx {cam.cx:.2f}, cy {cam.cy:.2f})")
            self.notes.append(f"camera: {self.camera_source}")
        return True

    def set_tool(self, t: float, visible: bool, u: float, v: float, confidence: float,
                 depth: float = math.nan, stamp: float | None = None) -> bool:
        """A tool observation arrived at ``t``; ``stamp``, where given, is the capture time of the
        image it was found in: a fresh tip from a stale image is stale."""
        self._observe_clock(t)
        if visible:
            if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(confidence)):
                return self._reject("tool observation rejected: non-finite pixel or confidence")
            if not (0.0 <= u <= self.width and 0.0 <= v <= self.height):
                return self._reject(f"tool observation rejected: pixel ({u:.1f}, {v:.1f}) outside the image")
            if not 0.0 <= confidence <= 1.0:
                return self._reject(f"tool observation rejected: confidence {confidence} outside [0, 1]")
            if math.isfinite(depth) and not 0.005 <= depth <= 0.5:
                return self._reject(f"tool observation rejected: depth {depth} m out of range")
        self.inp.tool = ToolSample(bool(visible), float(u), float(v), float(confidence), float(depth),
                                   _taken(t, stamp))
        if visible and confidence >= self.p.min_tool_confidence:
            self.inp.tool_seen = self.inp.tool.received
        return True

    def set_instruments(self, t: float, tools, stamp: float | None = None) -> bool:
        """Both instruments (``tools``: (visible, u, v, confidence) each, at most two) for the
        framing modes; the primary tool stays `set_tool`'s. The whole message is rejected when
        one entry is invalid (a half-valid pair would frame on one tool as if on two)."""
        self._observe_clock(t)
        tools = list(tools)
        if len(tools) > 2:
            return self._reject(f"instruments rejected: {len(tools)} tools (at most 2)")
        # an unseen instrument without a last position carries nothing (its track just began)
        tools = [x for x in tools if x[0] or (math.isfinite(x[1]) and math.isfinite(x[2]))]
        for visible, u, v, c in tools:
            if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(c)
                    and 0.0 <= u <= self.width and 0.0 <= v <= self.height and 0.0 <= c <= 1.0):
                return self._reject(f"instruments rejected: tip ({u}, {v}) or confidence {c} invalid")
        received = _taken(t, stamp)
        self.inp.instruments = tuple(ToolSample(bool(vis), float(u), float(v), float(c), math.nan, received)
                                     for vis, u, v, c in tools)
        return True

    def set_direction(self, t: float, du, dv, dz, source: str, ttl: float = 0.0,
                      strategy: str = "", droll=None) -> bool:
        """``source`` is the channel the command came on (the node passes "voice" for the voice
        topic and "predictor" for the predictor topic); anything but "voice" has predictor priority.
        ``droll`` (DirectionCommand.has_roll / droll): None leaves the roll about the optical axis
        free (the paper's law); -1, 0, +1 drives its rate to droll x roll_rate (0 holds it)."""
        self._observe_clock(t)
        channel = VOICE if source == VOICE else PREDICTOR
        if not _valid_direction(du, dv, dz) or (droll is not None and not _valid_direction(droll)):
            return self._reject(f"direction rejected: ({du}, {dv}, {dz}, roll {droll}) not in {{-1, 0, +1}}")
        if not _finite(ttl) or ttl < 0.0 or ttl > 30.0:
            return self._reject(f"direction rejected: ttl {ttl} s")
        if 0.0 <= t - self._accepted[channel] < 1.0 / self.p.max_direction_rate_hz:
            self.dropped[channel] += 1
            return self._reject(f"direction flood: more than {self.p.max_direction_rate_hz:.0f} commands/s "
                                f"on the {channel} channel, dropped ({self.dropped[channel]} so far)")
        self._accepted[channel] = t
        d = Direction(int(du), int(dv), int(dz), source, t,
                      ttl or (self.p.voice_timeout if channel == VOICE else self.p.direction_timeout), strategy,
                      None if droll is None else int(droll))
        if channel == VOICE:
            self.inp.voice = d
        else:
            self.inp.predictor = d
        return True

    def set_voice_stop(self, stop: bool) -> None:
        self.inp.voice_stop = bool(stop)
        if stop:
            self.inp.voice = None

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
        inp = self.inp
        inp.cleaning_lambda, inp.cleaning_q, inp.cleaning_hold = lambda_target, joint_target, hold_reason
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
            self.inp.cleaning_state = int(state)
            if t is not None:
                self._observe_clock(t)
                self.inp.cleaning_received = t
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
                "voice_stop": self.inp.voice_stop, "cleaning_state": self.inp.cleaning_state}

    # ----- one control cycle: freshness, latches, pivot, arbitration, law, filter, vetoes ----
    def step(self, t: float) -> Output:
        self._observe_clock(t)
        hold = self.check_latches() or self.check_fresh(t)
        if hold is not None:
            return self._held(hold, False)
        hold = self.pivot_state()
        if hold is not None:
            return self._held(hold, False, lam=self._lam, rcm_error_mm=self._rcm_mm)
        target = arbitrate(t, self._lam, self.q, self.inp, self.p, self.principal_point, self.L,
                           self.lam_d_baseline, (self.width, self.height))
        if isinstance(target, Hold):
            self.inp.lam_hold = None
            return self._held(target, True, feature=self._feature_of(t), lam=self._lam,
                              rcm_error_mm=self._rcm_mm)
        target = self._ramp_depth(target)
        self.inp.lam_hold = target.lam_hold
        if target.hold_depth:                    # a direction command (or its ramp): its depth outlasts it
            self.inp.lam_chosen = target.lam_hold
        elif target.forget_chosen:
            self.inp.lam_chosen = None
        law, res = self._law_and_filter(target)
        hold = self.veto(target, law, res.x) if res.ok else None
        if hold is not None and target.source == "baseline" and target.lam_d != self._lam:
            # A framing's depth change whose image motion works against the centring (with an
            # angled view axis, withdrawing shifts the view) would be held on for as long as
            # the tools stay where they are: centre first, at the depth the scope has.
            target = dataclasses.replace(target, lam_d=self._lam)
            law, res = self._law_and_filter(target)
            hold = self.veto(target, law, res.x) if res.ok else None
        info = dict(feature=(float(target.f[0]), float(target.f[1])),
                    feature_desired=(float(target.f_d[0]), float(target.f_d[1])), lam=self._lam,
                    lam_d=float(target.lam_d), rcm_error_mm=self._rcm_mm)
        if not res.ok:
            # Brake from the last feasible command (scaled: consistent with the pivot), not the
            # filter's joint-space ramp, which dragged the shaft 2.3 mm through the wall in 5 cycles.
            self.x_prev = self._brake(use_qp=False)[0]
            return self._command(Output(self.x_prev[: self.n].copy(), MODE_HOLD, f"safety filter: {res.status}",
                                        "none", qp_ok=False, qp_max_violation=res.max_violation,
                                        braking="scaled", **info))
        if hold is not None:
            return self._held(hold, True, **info)
        self.x_prev = res.x.copy()
        self.clock_note = ""
        qdot = self.x_prev[: self.n].copy()
        v_tip = self.kin.J_tip.dot(qdot)
        return self._command(Output(qdot, target.mode, "", target.source,
                                    tip_speed=math.sqrt(float(v_tip.dot(v_tip))), qp_ok=True,
                                    qp_max_violation=res.max_violation, framing=target.framing, **info))

    def _law_and_filter(self, target: Target):
        law = self.reference(target)
        res = self.filter.filter(self._x_ref, self.q, self.x_prev[: self.n], self._lam, self._rcm_J, self._p_rcm,
                                 self.trocar, self.kin.J_tip, self.kin.p_tip)
        return law, res

    def check_latches(self) -> Hold | None:
        if self.estop:
            return Hold(MODE_ESTOP, "e-stop latched: reset required", emergency=True)
        if self.fault:
            return Hold(MODE_FAULT, f"fault latched: {self.fault}; reset required", emergency=True)
        return None

    def check_fresh(self, t: float) -> Hold | None:
        if t < self.resync_until:
            return Hold(MODE_HOLD, "resynchronising")
        if self.q is None or not _age_ok(t, self.q_received, self.p.joint_state_timeout):
            return Hold(MODE_HOLD, "joint_states stale")
        if not _age_ok(t, self.image_received, self.p.image_timeout):
            return Hold(MODE_HOLD, "image stale")
        return None

    def pivot_state(self) -> Hold | None:
        """Kinematics at q (once per cycle), lambda, the RCM point and its Jacobian; a latched
        fault past rcm_fault_mm."""
        kin = self.kin
        kin.update(self.q)
        # 3-vectors as floats (a numpy call on a 3-vector costs more than the arithmetic)
        b0, b1, b2 = kin.p_base.tolist()
        t0, t1, t2 = kin.p_tip.tolist()
        c0, c1, c2 = self.trocar.tolist()
        a0, a1, a2 = t0 - b0, t1 - b1, t2 - b2                 # the shaft axis
        lam = ((c0 - b0) * a0 + (c1 - b1) * a1 + (c2 - b2) * a2) / (a0 * a0 + a1 * a1 + a2 * a2)
        self._lam = lam
        r0, r1, r2 = b0 + lam * a0, b1 + lam * a1, b2 + lam * a2  # the RCM point
        self._p_rcm = np.array((r0, r1, r2))
        d0, d1, d2 = r0 - c0, r1 - c1, r2 - c2
        self._rcm_mm = rcm_mm = 1000.0 * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if not math.isfinite(rcm_mm) or rcm_mm > self.p.rcm_fault_mm:
            self.fault = f"RCM error {rcm_mm:.2f} mm > {self.p.rcm_fault_mm} mm"
            return Hold(MODE_FAULT, self.fault, emergency=True)
        J = self._rcm_J                                        # [J_base + lam (J_tip - J_base), axis]
        J_b = kin.J_base
        J[:, : self.n] = J_b + lam * (kin.J_tip - J_b)          # on contiguous temporaries: in-place
        n = self.n                                             # ufuncs on the strided view cost 3x
        J[0, n], J[1, n], J[2, n] = a0, a1, a2
        return None

    def reference(self, target: Target):
        """The law's command for the target into self._x_ref (or the target's joint reference);
        returns the law's output (None for a joint reference)."""
        if target.x_ref is not None:
            self._x_ref[:] = target.x_ref
            return None
        jl = (dict(q=self.q, q_lower=self.kin.lower, q_upper=self.kin.upper)
              if self.p.gains.k_joint_limits > 0 else {})
        law = self.law.compute(self.kin, self.K, target.f, target.f_d, target.z_d, self._lam, target.lam_d,
                               self.trocar, hold_depth=target.hold_depth, droll=target.droll,
                               J_rcm=self._rcm_J, p_rcm=self._p_rcm, **jl)   # J_rcm: once per cycle
        self._x_ref[: self.n] = law.qdot
        self._x_ref[self.n] = law.lam_dot
        return law

    def veto(self, target: Target, law, x: np.ndarray) -> Hold | None:
        """Never let the filter's nearest feasible command work against the task (near a joint
        limit it can: the projection is in joint space): hold instead."""
        if law is None:
            return None
        e_u, e_v = target.f_d[0] - target.f[0], target.f_d[1] - target.f[1]
        if math.hypot(e_u, e_v) > self.p.feature_deadband_px:
            J_f = law.J[:2, : self.n]
            f0, f1 = J_f.dot(x[: self.n]).tolist()
            away = f0 * e_u + f1 * e_v
            if away < 0:
                # Holding would brake from the last command, which moves the view too (a switch of
                # direction cannot turn within one cycle's acceleration): veto only a command
                # worse than that braking.
                fb = brake_scale(self.x_prev[: self.n], self._a_dt) * J_f.dot(self.x_prev[: self.n])
                if away < fb[0] * e_u + fb[1] * e_v - 1e-9:
                    return Hold(MODE_HOLD, "safety filter: its command would move the view away from the target")
        ref = self._x_ref[self.n]
        if ref * x[self.n] < 0 and abs(ref) > 0.01 and abs(x[self.n]) > 0.002:
            return Hold(MODE_HOLD, "safety filter: its command would reverse the depth motion")
        return None

    def _feature_of(self, t: float) -> tuple[float, float]:
        tool = self.inp.tool
        if tool_usable(tool, t, self.p):
            return (tool.u, tool.v)
        return (float(self.principal_point[0]), float(self.principal_point[1]))

    def _command(self, out: Output) -> Output:
        """The position interface: integrate the command from the measured pose (restarted from
        it when the arm is at rest and not tracking, or after stale joint states)."""
        if self.p.command_interface == "position" and self.q is not None:
            if self.q_cmd is None or (out.mode != MODE_TRACKING and not out.qdot.any()):
                self.q_cmd = self.q.copy()
            self.q_cmd = self.q_cmd + self.dt * out.qdot
            out.q_cmd = self.q_cmd.copy()
        return out

    def _brake(self, use_qp: bool) -> tuple[np.ndarray, str]:
        """The braking command (module docstring): zero once at rest."""
        s = brake_scale(self.x_prev[: self.n], self._a_dt)
        if s == 0.0:
            return np.zeros(self.n + 1), "at rest"
        scaled = s * self.x_prev
        if use_qp:
            res = self.filter.filter(scaled, self.q, self.x_prev[: self.n], self._lam, self._rcm_J, self._p_rcm,
                                     self.trocar, self.kin.J_tip, self.kin.p_tip)
            if res.ok and np.linalg.norm(res.x[: self.n]) <= np.linalg.norm(self.x_prev[: self.n]) + 1e-12:
                return res.x.copy(), "QP"
        return scaled, "scaled"

    def _ramp_depth(self, target: Target) -> Target:
        """A direction command's depth push through the ramp (``depth_ramp_s``): the push
        lam_d - lam moves to the command's dz step, and back to zero after it, at one step per
        depth_ramp_s, so a "closer" (or one predicted approach, alive for its TTL) starts and
        stops the scope over that time instead of within a cycle (a trapezoidal speed); a held
        command reaches the same speed. While the push decays after the command, whoever drives
        moves the depth by it, and the depth to hold is where that motion ends. Open loop (lam_d
        stays relative to the present depth), so the depth servo keeps its first-order
        response. Restarts from zero after every hold and cleaning step."""
        if target.mode != MODE_TRACKING:             # the cleaning sequence keeps its own timing
            self._depth_push = 0.0
            return target
        rate, push = self._push_rate, self._depth_push
        push += min(max(target.depth_step - push, -rate), rate)
        self._depth_push = push
        if push == 0.0 and target.depth_step == 0.0:
            return target
        return dataclasses.replace(target, lam_d=self._lam + push, lam_hold=self._lam, hold_depth=True)

    def _held(self, h: Hold, state_known: bool, **info) -> Output:
        """Brake (the braking QP where the pivot state is known and it is no emergency)."""
        self._depth_push = 0.0
        x, how = self._brake(state_known and not h.emergency)
        self.x_prev = x
        reason = h.reason
        if h.mode == MODE_ESTOP and self.reset_refused:
            reason = f"{reason} ({self.reset_refused})"
        if self.clock_note and h.mode == MODE_HOLD:
            reason = f"{reason} ({self.clock_note})"
        tip = float(np.linalg.norm(self.kin.J_tip @ x[: self.n])) if state_known else 0.0
        return self._command(Output(x[: self.n].copy(), h.mode, reason, "none", tip_speed=tip, braking=how, **info))

    def brake_on_error(self, reason: str) -> Output:
        """For a node whose cycle raised, or that is shutting down: brake without the model."""
        x, how = self._brake(use_qp=False)
        self.x_prev = x
        return self._command(Output(x[: self.n].copy(), MODE_HOLD, reason, "none", braking=how))

    def warm_up(self, q) -> None:
        """One untimed pass through kinematics, law and filter at q, then the filter's warm
        start is forgotten. Why: first calls load LAPACK paths and allocate BLAS buffers (tens
        of ms, prefaulted when memory is locked); that belongs to start-up, not to the first
        cycle. No state of the controller (inputs, latches, last command) is touched."""
        q_saved, fault_saved = self.q, self.fault
        self.q = np.asarray(q, dtype=float)
        try:
            self.pivot_state()
            pp = self.principal_point
            for hold_depth, droll in ((False, None), (True, None), (True, 0)):
                target = Target("warm-up", MODE_TRACKING, pp + 30.0, pp, self.p.z_d, self._lam,
                                hold_depth=hold_depth, droll=droll)
                self.reference(target)
                self.filter.filter(self._x_ref, self.q, np.zeros(self.n), self._lam, self._rcm_J, self._p_rcm,
                                   self.trocar, self.kin.J_tip, self.kin.p_tip)
        finally:
            self.q, self.fault = q_saved, fault_saved
            self.filter.reset()
