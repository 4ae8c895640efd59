"""Privileged expert camera operator for simulated procedures (the source of expert data).

The expert reads ground truth (instrument tips, working distance, smoke density, lens
state, the surgical task at hand) and answers each situation with one of the paper's
Table I strategies (C1..C12). Every strategy is expressed as discrete directions
(du, dv, dz in {-1, 0, +1}: camera motion, +du view moves right, +dv view moves down,
+dz advance) sent to the product's ``ControllerCore`` in predictor mode with source
"expert", so the recorded camera motion is what that controller (staleness, arbitration,
QP safety filter) makes of the commands.

The expert runs the product's law, nothing else: ``ControllerCore`` built by
``controller_from_params`` from config/controller.yaml (the expert's style overrides the
step sizes and the depth gain). Its direction commands carry a roll axis
(``set_direction(..., droll=)``, DirectionCommand ``has_roll``/``droll``), so the law has
the depth row (held depth while directions drive) and the roll row (omega_z = droll x
roll_rate; droll = 0 holds the roll rate at zero, the horizon still tilts as the scope
pivots, which is what roll levelling, C8, corrects). The procedure runner passes ``droll`` to
``set_direction`` like any direction source.

Strategies (names in the truth sidecar):

  C1  stable_hold                  (0, 0, 0)
  C2  small_recentering            short pulses toward the tool, inside ~2.5 deadbands
  C3  depth_approach               (0, 0, +1) until the task's working distance
  C4  depth_withdrawal             (0, 0, -1) until the task's working distance
  C5  horizontal_tracking          (+-1, 0, 0) while the tool moves / is far off horizontally
  C6  vertical_tracking            (0, +-1, 0) likewise vertically
  C7  yaw_pitch_reframing          (+-1, +-1, 0) for a large diagonal offset (with a
                                   0-degree scope pivoting about the trocar, du/dv *are*
                                   yaw/pitch of the scope; the label names the diagonal case)
  C8  roll_leveling                (0, 0, 0) + droll = -+1 (the law's roll row)
  C9  visibility_mild_retreat      (.., .., -1) on smoke: back off, keep the tool framed
  C10 contamination_withdrawal     (0, 0, -1) out, (0, 0, 0) while cleaning, (0, 0, +1) back
  C11 local_workspace_shift        small composite (du, dv[, dz]) to a nearby work site
  C12 global_workspace_transition  larger composite: lateral toward a far site + withdraw

Expert styles differ per procedure (``ExpertParams.sample``): step sizes (speed),
deadband, reaction latency, preferred working distances, occasional overshoot.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.controller import ControllerCore, ControllerParams, controller_from_params
from lapcam_nodes.core.params import resolve_path, ros_params

STRATEGIES = (
    "stable_hold", "small_recentering", "depth_approach", "depth_withdrawal", "horizontal_tracking",
    "vertical_tracking", "yaw_pitch_reframing", "roll_leveling", "visibility_mild_retreat",
    "contamination_withdrawal", "local_workspace_shift", "global_workspace_transition",
)
STRATEGY_CLUSTER = {name: f"C{i + 1}" for i, name in enumerate(STRATEGIES)}


# =========================================================================== controller set-up
def controller_params_from_yaml(path: str | Path | None = None, **overrides: Any) -> ControllerParams:
    """ControllerParams as the controller node builds them: config/controller.yaml (or ``path``)
    through the product's one reader, ``overrides`` in its flat names (mode, s_u, k_lambda, ...),
    joint limits from config/robot.yaml's URDF. An override that is no controller parameter is
    an error (a misspelt name must not leave the default in place unnoticed)."""
    ControllerParams.from_flat(overrides, strict=True)     # as sim.closed_loop checks its --set
    flat = ros_params(resolve_path(path if path is not None else "config/controller.yaml"))
    robot = ros_params(resolve_path("config/robot.yaml"))
    return ControllerParams.from_flat({**flat, **overrides}, robot["urdf_path"], robot["joint_names"])


def expert_controller(camera: CameraModel, robot: Mapping[str, Any], **overrides: Any) -> ControllerCore:
    """The expert's ControllerCore, built as the node builds its own (controller_from_params), in
    predictor mode with the expert's overrides (flat names: rate_hz, s_u, s_v, s_z_mm, k_lambda)."""
    return controller_from_params(controller_params_from_yaml(**{"mode": "predictor", **overrides}), robot, camera)


def horizon_roll(R: np.ndarray) -> float:
    """Angle (rad) of the camera x axis from the horizontal line perpendicular to the view axis."""
    z, x = R[:, 2], R[:, 0]
    h = np.cross(z, [0.0, 0.0, 1.0])
    n = np.linalg.norm(h)
    if n < 1e-9:
        return 0.0
    h = h / n
    return math.atan2(float(np.dot(np.cross(h, x), z)), float(np.dot(h, x)))


# =========================================================================== expert style
@dataclass
class ExpertParams:
    """One expert's style. Pixel quantities are fractions of the image width."""

    step_frac: float = 0.11            # s_u = s_v = step_frac * width (px per direction step)
    s_z_mm: float = 5.0                # mm per depth step (speed = k_lambda * s_z_mm per s)
    k_lambda: float = 2.0              # 1/s, the law's depth gain while this expert drives
    deadband_frac: float = 0.09        # no lateral correction inside this radius
    track_speed_frac: float = 0.07     # tool image speed (width/s) that counts as "moving"
    latency_s: float = 0.4             # perception-to-action delay
    overshoot_prob: float = 0.25       # chance that a motion is carried on past its goal
    overshoot_s: float = 0.35
    z_close_mm: float = 55.0           # preferred working distances per task class
    z_mid_mm: float = 75.0
    z_wide_mm: float = 100.0
    depth_tol: float = 0.12            # relative error that starts a depth correction
    smoke_threshold: float = 0.16      # perceived smoke density that triggers the retreat
    smoke_retreat_s: float = 1.1
    contamination_delay_s: float = 0.8  # extra time to judge "the lens is dirty"
    clean_withdraw: float = 0.18       # withdraw by this much penetration ratio before the scope goes out
    withdraw_s_z_mm: float = 25.0      # depth step while withdrawing / re-inserting for cleaning
    clean_s: float = 5.0               # time outside for washing and wiping
    roll_tol_deg: float = 14.0
    recentre_pulse_s: float = 0.4
    decision_hz: float = 10.0
    seed: int = 0

    @classmethod
    def sample(cls, seed: int) -> "ExpertParams":
        rng = np.random.default_rng([int(seed), 31337])
        u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
        return cls(step_frac=u(0.08, 0.14), s_z_mm=u(4.0, 7.0), deadband_frac=u(0.07, 0.12),
                   track_speed_frac=u(0.05, 0.09), latency_s=u(0.25, 0.7), overshoot_prob=u(0.1, 0.4),
                   overshoot_s=u(0.2, 0.5), z_close_mm=u(48.0, 60.0), z_mid_mm=u(68.0, 82.0),
                   z_wide_mm=u(92.0, 110.0), depth_tol=u(0.10, 0.15), smoke_threshold=u(0.12, 0.2),
                   smoke_retreat_s=u(0.8, 1.6), contamination_delay_s=u(0.5, 1.2), clean_withdraw=u(0.15, 0.22),
                   withdraw_s_z_mm=u(22.0, 30.0), clean_s=u(4.0, 7.0), roll_tol_deg=u(12.0, 20.0),
                   recentre_pulse_s=u(0.3, 0.5), seed=int(seed))

    def to_dict(self) -> dict:
        return asdict(self)


# =========================================================================== observations, commands
@dataclass
class Observation:
    """What the privileged expert perceives at time t (ground truth)."""

    t: float
    uv1: np.ndarray | None             # primary tip pixel (None: not in view)
    present1: bool
    uv2: np.ndarray | None             # second tip pixel (None: not in view)
    present2: bool
    z: float                           # working distance (m) at the image centre
    lam: float                         # penetration ratio
    roll_deg: float                    # horizon roll relative to the start
    smoke: float                       # perceived smoke density 0..1
    contaminated: bool                 # lens has an active splatter
    task: str                          # current surgical task kind
    distance: str                      # "close" | "mid" | "wide": the task's working distance class
    site_uv: np.ndarray | None = None  # pixel of the task's work site (global/local moves)
    two_tools: bool = False            # the task uses both instruments


@dataclass
class Command:
    du: int
    dv: int
    dz: int
    droll: int
    strategy: str
    phase: str = ""


@dataclass
class _Motion:
    """A strategy being executed: its direction, until a condition or a time."""

    strategy: str
    du: int = 0
    dv: int = 0
    dz: int = 0
    droll: int = 0
    until: float = math.inf
    phase: str = ""
    started: float = 0.0


class ExpertOperator:
    """State machine choosing a strategy per decision tick; see the module docstring."""

    def __init__(self, params: ExpertParams, width: int, height: int, scope_length: float,
                 lateral_speed_px: float = 0.0, lambda_max: float = 0.9) -> None:
        self.p = params
        self.lateral_speed_px = float(lateral_speed_px)  # image speed of a unit lateral command (px/s)
        self.lambda_max = float(lambda_max)
        self.lambda_clean = lambda_max
        self.cmd_hist: deque[tuple[float, int, int]] = deque(maxlen=64)
        self.w, self.h = int(width), int(height)
        self.L = float(scope_length)
        self.rng = np.random.default_rng([params.seed, 777])
        self.history: deque[Observation] = deque(maxlen=int(10 * params.decision_hz))
        self.mode = "normal"
        self.motion: _Motion | None = None
        self.overshoot: _Motion | None = None
        self.smoke_done = False
        self.contam_seen_t: float | None = None
        self.lam_before_clean: float | None = None
        self.clean_started: float | None = None
        self.clean_done_t: float | None = None   # set when the lens has been wiped
        self.request_clean = False              # True once: the runner wipes the lens
        self.depth_active: _Motion | None = None
        self.log: list[tuple[float, Command]] = []
        # Stall detection: a motion the safety filter / joint limits stop is given up.
        self._prog_t, self._prog_v = 0.0, 0.0
        self.depth_block_until = -math.inf
        self.lateral_block_until = -math.inf
        self.roll_block_until = -math.inf
        self.stalls: list[tuple[float, str]] = []

    # ------------------------------------------------------------------ helpers
    @property
    def deadband(self) -> float:
        return self.p.deadband_frac * self.w

    def perceived(self, t: float) -> Observation | None:
        """The latest observation at least ``latency_s`` old."""
        for ob in reversed(self.history):
            if ob.t <= t - self.p.latency_s + 1e-9:
                return ob
        return None

    def _target(self, ob: Observation) -> np.ndarray | None:
        if ob.two_tools and ob.uv1 is not None and ob.uv2 is not None:
            return 0.6 * ob.uv1 + 0.4 * ob.uv2
        if ob.uv1 is not None:
            return ob.uv1
        return None

    def _target_speed(self, t_ref: float) -> float:
        """Net image speed (px/s) of the framing target over the last second of perceived history
        (net displacement: a fast small oscillation, e.g. dissection, is not "moving")."""
        pts = [(o.t, self._target(o)) for o in self.history if t_ref - 1.0 - 1e-9 <= o.t <= t_ref + 1e-9]
        pts = [(tt, p) for tt, p in pts if p is not None]
        if len(pts) < 2 or pts[-1][0] - pts[0][0] < 0.3:
            return 0.0
        return float(np.linalg.norm(pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0]))

    def z_desired(self, distance: str) -> float:
        return 1e-3 * {"close": self.p.z_close_mm, "mid": self.p.z_mid_mm, "wide": self.p.z_wide_mm}[distance]

    def _progress(self, t: float, value: float, step: float, limit_s: float) -> bool:
        """True while ``value`` has moved by ``step`` within the last ``limit_s`` (else: stalled)."""
        if abs(value - self._prog_v) >= step:
            self._prog_t, self._prog_v = t, value
        return t - self._prog_t <= limit_s

    def _start_progress(self, t: float, value: float) -> None:
        self._prog_t, self._prog_v = t, value

    def _finish(self, t: float, m: _Motion) -> None:
        """A motion reached its goal; maybe carry it on a little (overshoot)."""
        if m.strategy != "stable_hold" and self.rng.random() < self.p.overshoot_prob:
            self.overshoot = _Motion(m.strategy, m.du, m.dv, m.dz, m.droll, until=t + self.p.overshoot_s,
                                     phase="overshoot")

    # ------------------------------------------------------------------ main
    def update(self, t: float, ob: Observation, lam_now: float) -> Command:
        """One decision tick. Scene perception is delayed by ``latency_s``; the scope's own
        insertion (lambda) and the working distance are felt / judged without that delay,
        and the expert discounts the image motion its own recent commands are causing."""
        self.history.append(ob)
        per = self.perceived(t)
        if per is None:
            cmd = Command(0, 0, 0, 0, "stable_hold")
        else:
            shift = np.zeros(2)
            if self.lateral_speed_px > 0 and len(self.cmd_hist) > 1:
                h = list(self.cmd_hist)
                for (t0, du, dv), (t1, _, _) in zip(h, h[1:] + [(t, 0, 0)]):
                    if t1 > per.t:
                        shift += np.array([du, dv]) * (t1 - max(t0, per.t))
                shift *= 0.8 * self.lateral_speed_px
            ob_use = Observation(**{**per.__dict__, "z": ob.z, "lam": ob.lam,
                                    "uv1": None if per.uv1 is None else per.uv1 - shift,
                                    "uv2": None if per.uv2 is None else per.uv2 - shift,
                                    "site_uv": None if per.site_uv is None else per.site_uv - shift})
            cmd = self._decide(t, ob_use, lam_now)
        self.cmd_hist.append((t, cmd.du, cmd.dv))
        self.log.append((t, cmd))
        return cmd

    def _decide(self, t: float, ob: Observation, lam_now: float) -> Command:
        p = self.p
        # ---- C10: contamination (withdraw, clean, re-insert)
        if self.mode == "normal" and ob.contaminated:
            if self.contam_seen_t is None:
                self.contam_seen_t = t
            if t - self.contam_seen_t >= p.contamination_delay_s:
                self.mode, self.lam_before_clean = "c_withdraw", lam_now
                self.lambda_clean = min(lam_now + p.clean_withdraw, self.lambda_max - 0.01)
                self.motion = self.overshoot = self.depth_active = None
                self._start_progress(t, lam_now)
        elif not ob.contaminated and self.mode == "normal":
            self.contam_seen_t = None
        if self.mode == "c_withdraw":
            if not self._progress(t, lam_now, 0.002, 1.0):
                # The scope does not come out further (joint limits): clean from here.
                self.stalls.append((t, "withdraw"))
                self.lambda_clean = lam_now
            if lam_now >= self.lambda_clean - 0.005:
                self.mode, self.clean_started = "c_clean", t
            else:
                return Command(0, 0, -1, 0, "contamination_withdrawal", "withdraw")
        if self.mode == "c_clean":
            if t - self.clean_started >= p.clean_s:
                if self.clean_done_t is None:
                    self.clean_done_t = t
                    self.request_clean = True
                self.mode = "c_reinsert"
                self._start_progress(t, lam_now)
            else:
                return Command(0, 0, 0, 0, "contamination_withdrawal", "clean")
        if self.mode == "c_reinsert":
            stalled = not self._progress(t, lam_now, 0.002, 1.5)
            if stalled:
                self.stalls.append((t, "reinsert"))
            if stalled or lam_now <= (self.lam_before_clean or 0.55) + 0.002:
                self.mode = "normal"
                self.contam_seen_t = None
                self.clean_done_t = None
            else:
                return Command(0, 0, 1, 0, "contamination_withdrawal", "reinsert")

        tgt = self._target(ob)
        centre = np.array([self.w / 2.0, self.h / 2.0])
        e = None if tgt is None else tgt - centre

        # ---- C9: smoke
        if self.mode == "normal" and ob.smoke > p.smoke_threshold and not self.smoke_done:
            dur = p.smoke_retreat_s * (1.6 if ob.smoke > 0.45 else 1.0)
            self.mode, self.smoke_done = "smoke_retreat", True
            du = dv = 0
            if e is not None and np.linalg.norm(e) > self.deadband:
                du, dv = self._lateral_dirs(e, 0.35)
            self.motion = _Motion("visibility_mild_retreat", du, dv, -1, until=t + dur, phase="retreat")
            self.overshoot = self.depth_active = None
        if self.mode == "smoke_retreat":
            if t < self.motion.until:
                m = self.motion
                return Command(m.du, m.dv, m.dz, 0, m.strategy, m.phase)
            self.mode, self.motion = "smoke_wait", None
        if self.mode == "smoke_wait":
            if ob.smoke < 0.6 * p.smoke_threshold:
                self.mode = "normal"
            else:
                return Command(0, 0, 0, 0, "stable_hold", "smoke")
        if ob.smoke < 0.5 * p.smoke_threshold:
            self.smoke_done = False

        # ---- overshoot carried on
        if self.overshoot is not None:
            if t < self.overshoot.until:
                m = self.overshoot
                return Command(m.du, m.dv, m.dz, m.droll, m.strategy, m.phase)
            self.overshoot = None

        # ---- C12 / C11: task-driven workspace moves
        z_des = self.z_desired(ob.distance)
        if ob.task in ("global_transition", "local_shift") and ob.site_uv is not None:
            es = ob.site_uv - centre
            name = "global_workspace_transition" if ob.task == "global_transition" else "local_workspace_shift"
            goal = (0.12 if ob.task == "global_transition" else 0.5 * p.deadband_frac) * self.w
            on = self.motion is not None and self.motion.strategy == name
            if np.linalg.norm(es) > (goal if on else max(goal, self.deadband)):
                du, dv = self._lateral_dirs(es, 0.3, (self.motion.du, self.motion.dv) if on else None)
                dz = 0
                if ob.task == "global_transition" and ob.z < z_des * (1 - 0.5 * p.depth_tol):
                    dz = -1
                elif ob.task == "local_shift" and abs(ob.z - z_des) > 0.5 * p.depth_tol * z_des:
                    dz = 1 if ob.z > z_des else -1
                self.motion = _Motion(name, du, dv, dz)
                return Command(du, dv, dz, 0, name)
            if on:
                self._finish(t, self.motion)
                self.motion = None

        # ---- keep the tool from leaving: lateral first when it is near the edge
        urgent = e is not None and (abs(e[0]) > 0.36 * self.w or abs(e[1]) > 0.36 * self.h)

        # ---- C3 / C4: depth to the task's working distance
        if not urgent and math.isfinite(ob.z):
            err = ob.z - z_des
            m = self.depth_active
            if m is None and abs(err) > p.depth_tol * z_des and t >= self.depth_block_until:
                m = self.depth_active = _Motion("depth_approach" if err > 0 else "depth_withdrawal",
                                                dz=1 if err > 0 else -1)
                self.motion = None
                self._start_progress(t, ob.z)
            if m is not None:
                going = (m.dz > 0 and err > p.depth_tol / 3 * z_des) or (m.dz < 0 and err < -p.depth_tol / 3 * z_des)
                if going and not self._progress(t, ob.z, 0.0015, 1.5):
                    # Blocked (no-go plane, joint limits): give up for a while.
                    self.stalls.append((t, m.strategy))
                    self.depth_block_until, going = t + 3.0, False
                    self.depth_active = None
                elif going:
                    return Command(0, 0, m.dz, 0, m.strategy)
                else:
                    self._finish(t, m)
                    self.depth_active = None

        # ---- C2 / C5 / C6 / C7: lateral framing of the tool(s)
        if e is not None:
            r = float(np.linalg.norm(e))
            m = self.motion
            if m is not None and m.strategy == "small_recentering":
                if t < m.until:
                    return Command(m.du, m.dv, 0, 0, m.strategy, m.phase)
                self.motion = m = None if t >= m.until + 0.3 else m
                if m is not None:  # short pause between pulses
                    return Command(0, 0, 0, 0, "stable_hold")
            if m is not None and m.strategy in ("horizontal_tracking", "vertical_tracking", "yaw_pitch_reframing"):
                if self._keep_going(m, e) and t - m.started > 8.0:
                    self.stalls.append((t, m.strategy))   # the view does not get there: give up
                    self.lateral_block_until = t + 2.0
                    self.motion = None
                    return Command(0, 0, 0, 0, "stable_hold")
                if self._keep_going(m, e):
                    return Command(m.du, m.dv, 0, 0, m.strategy)
                self._finish(t, m)
                self.motion = None
                return Command(0, 0, 0, 0, "stable_hold")
            if r > self.deadband and t >= self.lateral_block_until:
                speed = self._target_speed(ob.t)
                ax, ay = abs(e[0]) / self.w, abs(e[1]) / self.w
                if r > 2.2 * self.deadband and min(ax, ay) > 0.45 * max(ax, ay):
                    du, dv = self._lateral_dirs(e, 0.3)
                    self.motion = _Motion("yaw_pitch_reframing", du, dv)
                elif speed > p.track_speed_frac * self.w or r > 2.5 * self.deadband:
                    if abs(e[0]) >= abs(e[1]):
                        self.motion = _Motion("horizontal_tracking", du=int(np.sign(e[0])))
                    else:
                        self.motion = _Motion("vertical_tracking", dv=int(np.sign(e[1])))
                else:
                    du, dv = self._lateral_dirs(e, 0.5)
                    self.motion = _Motion("small_recentering", du, dv, until=t + p.recentre_pulse_s)
                m = self.motion
                m.started = t
                return Command(m.du, m.dv, 0, 0, m.strategy)

        # ---- C8: roll leveling when nothing else needs doing
        m = self.motion
        if m is not None and m.strategy == "roll_leveling":
            if t - m.started > 4.0:
                self.stalls.append((t, "roll_leveling"))
                self.roll_block_until = t + 5.0
                self.motion = None
            elif abs(ob.roll_deg) > p.roll_tol_deg / 3:
                m.droll = -int(np.sign(ob.roll_deg))
                return Command(0, 0, 0, m.droll, m.strategy)
            self.motion = None
        elif (abs(ob.roll_deg) > p.roll_tol_deg and (e is None or np.linalg.norm(e) < self.deadband)
              and t >= self.roll_block_until):
            self.motion = _Motion("roll_leveling", droll=-int(np.sign(ob.roll_deg)), started=t)
            return Command(0, 0, 0, self.motion.droll, "roll_leveling")

        self.motion = None
        return Command(0, 0, 0, 0, "stable_hold")

    @staticmethod
    def _lateral_dirs(e: np.ndarray, minor: float, prev: tuple[int, int] | None = None) -> tuple[int, int]:
        """Signs of the error components; a component below ``minor`` x the larger one is dropped.

        With ``prev`` (the direction being executed) a component is kept down to 0.6 x minor
        and only added above 1.4 x minor (hysteresis: no flicker at the boundary)."""
        ax, ay = abs(e[0]), abs(e[1])
        big = max(ax, ay, 1e-9)
        lim = [minor, minor]
        if prev is not None:
            lim = [minor * (0.6 if prev[i] else 1.4) for i in range(2)]
        du = int(np.sign(e[0])) if ax >= lim[0] * big else 0
        dv = int(np.sign(e[1])) if ay >= lim[1] * big else 0
        return du, dv

    def _keep_going(self, m: _Motion, e: np.ndarray) -> bool:
        """A tracking motion goes on while the error along its own direction exceeds half a deadband."""
        d = np.array([m.du, m.dv], float)
        return float(e @ d / np.linalg.norm(d)) > 0.5 * self.deadband


def strategy_intervals(log: list[tuple[float, Command]], t_end: float) -> list[dict]:
    """Merge the per-tick command log into intervals of constant (strategy, direction, phase)."""
    out: list[dict] = []
    for t, c in log:
        key = (c.strategy, c.du, c.dv, c.dz, c.droll, c.phase)
        if out and out[-1]["_key"] == key:
            continue
        if out:
            out[-1]["t_e"] = round(t, 4)
        out.append({"_key": key, "t_s": round(t, 4), "t_e": None, "strategy": c.strategy,
                    "cluster": STRATEGY_CLUSTER[c.strategy], "direction": [c.du, c.dv, c.dz],
                    "droll": c.droll, "phase": c.phase})
    if out:
        out[-1]["t_e"] = round(t_end, 4)
    for d in out:
        d.pop("_key")
        if d["strategy"] == "yaw_pitch_reframing":
            d["approximated"] = "yaw/pitch of the 0-degree scope = combined du, dv pivot about the trocar"
    return out
