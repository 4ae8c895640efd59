"""A model of a human camera assistant, the manual arm of the closed-loop comparison.

The assistant knows what a human at the table knows (where the instruments are, the task
at hand, smoke, a dirty lens): its decisions are the simulator's expert operator
(sim/expert.py ExpertOperator, the paper's strategies) seen through human limits:

* reaction delay 0.3-0.8 s (perception to action; drawn per procedure, grows with fatigue);
* overshoot: a motion is carried on past its goal more often and longer than the expert
  does (the stop decision is late by the reaction delay, McRuer's crossover model);
* physiological tremor, 8-12 Hz, as an angular oscillation of the scope about the trocar
  (the hand moves the handle, the trocar is the pivot), band-limited noise from a sum of
  sinusoids, amplitude growing with fatigue;
* fatigue over a long run: tremor amplitude and delay grow linearly with time, and a slow
  postural drift (0.1-0.5 Hz) adds to the pose.
Parameter values and their sources: docs/predictor.md ("The human camera-assistant model").
``run_arm`` is the comparison loop (scripts/compare_closed_loop.py): any arm on the scenario
of a held-out procedure seed, with the paper's metrics.

The tremor is a joint velocity that keeps the remote centre of motion: the camera's
angular velocity about its x and y axes is prescribed and the shaft point at the trocar
must not move (least-squares through pinv([J_cam,omega; J_rcm])).
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

#: Task list of the comparison scenarios (no lens contamination: the cleaning sequence is not in this loop).
TASKS = ("sweep", "dissection", "local_shift", "suturing", "global_transition", "inspect", "two_instruments",
         "exchange", "sweep")
ARMS = ("full", "full+reactive", "reactive", "human")


@dataclass
class AssistantParams:
    delay_s: tuple[float, float] = (0.3, 0.8)       # reaction delay range (drawn per procedure)
    tremor_hz: tuple[float, float] = (8.0, 12.0)    # physiological tremor band
    tremor_mrad_rms: float = 1.2                    # angular tremor of the scope at the start (rms, per axis)
    drift_hz: tuple[float, float] = (0.1, 0.5)      # postural sway band
    drift_mrad_rms: float = 2.0                     # angular sway at the start (rms, per axis)
    fatigue_per_min: float = 0.10                   # +10 % tremor / sway amplitude per minute held
    delay_fatigue_per_min: float = 0.03             # +3 % reaction delay per minute
    overshoot_prob: float = 0.5                     # share of motions carried past the goal
    overshoot_s: tuple[float, float] = (0.3, 0.6)
    n_sines: int = 12                               # components of the band-limited noise
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


class BandNoise:
    """Zero-mean band-limited noise with unit rms: sum of sinusoids, random frequencies in the
    band and random phases (deterministic per seed); its derivative is analytic."""

    def __init__(self, band: tuple[float, float], n: int, rng: np.random.Generator, dims: int = 2) -> None:
        self.f = rng.uniform(band[0], band[1], (dims, n))
        self.phi = rng.uniform(0, 2 * math.pi, (dims, n))
        self.a = math.sqrt(2.0 / n)

    def value(self, t: float) -> np.ndarray:
        return self.a * np.sin(2 * math.pi * self.f * t + self.phi).sum(1)

    def rate(self, t: float) -> np.ndarray:
        return self.a * (2 * math.pi * self.f * np.cos(2 * math.pi * self.f * t + self.phi)).sum(1)


class HumanAssistant:
    """Decisions (ExpertOperator with human delay / overshoot) + hand motion (tremor, drift)."""

    def __init__(self, expert_params, p: AssistantParams, width: int, height: int, scope_length: float,
                 lateral_speed_px: float, lambda_max: float) -> None:
        from sim.expert import ExpertOperator

        rng = np.random.default_rng([int(p.seed), 4242])
        self.p = p
        self.delay0 = float(rng.uniform(*p.delay_s))
        ep = expert_params
        ep.latency_s = self.delay0
        ep.overshoot_prob = p.overshoot_prob
        ep.overshoot_s = float(rng.uniform(*p.overshoot_s))
        self.ep = ep
        self.op = ExpertOperator(ep, width, height, scope_length, lateral_speed_px=lateral_speed_px,
                                 lambda_max=lambda_max)
        self.tremor = BandNoise(p.tremor_hz, p.n_sines, rng)
        self.drift = BandNoise(p.drift_hz, p.n_sines, rng)

    def fatigue(self, t: float) -> float:
        return 1.0 + self.p.fatigue_per_min * t / 60.0

    def update(self, t: float, ob, lam: float):
        self.op.p.latency_s = self.delay0 * (1.0 + self.p.delay_fatigue_per_min * t / 60.0)
        return self.op.update(t, ob, lam)

    @property
    def request_clean(self) -> bool:
        return self.op.request_clean

    @request_clean.setter
    def request_clean(self, v: bool) -> None:
        self.op.request_clean = v

    @property
    def mode(self) -> str:
        return self.op.mode

    @property
    def lambda_clean(self) -> float:
        return self.op.lambda_clean

    def hand_omega(self, t: float) -> np.ndarray:
        """Camera angular velocity (rad/s, about camera x and y) of tremor + drift at t."""
        k = self.fatigue(t) * 1e-3
        return k * (self.p.tremor_mrad_rms * self.tremor.rate(t) + self.p.drift_mrad_rms * self.drift.rate(t))

    def hand_qdot(self, t: float, kin, q: np.ndarray, lam: float) -> np.ndarray:
        """Joint velocity of the hand's unsteadiness that keeps the trocar point fixed."""
        kin.update(q)
        J_rcm = kin.J_base + lam * (kin.J_tip - kin.J_base)
        A = np.vstack([kin.J_cam[3:6], J_rcm])
        b = np.zeros(6)
        b[:2] = self.hand_omega(t)
        return np.linalg.pinv(A, rcond=1e-6) @ b


# =========================================================================== comparison loop
def run_arm(seed: int, arm: str, duration: float, model_path: str, width: int = 320, height: int = 240,
            fps: float = 15.0, control_hz: float = 100.0, quantize: str = "none", root: str | Path = ".",
            min_axis_prob: float | None = None, overrides: dict | None = None) -> dict:
    """One arm ("full" | "full+reactive" | "reactive" | "human" | "expert") on the scenario of a held-out seed: the
    procedure generator's script and effects, the product's ControllerCore; returns the metrics
    (offline/metrics.py) and a short trace for the figure. Ground truth is read for the human /
    expert arms' perception (a person sees the scene) and for the metrics only. ``overrides``:
    flat controller parameters (config/controller.yaml names) for this arm's controller."""
    import cv2

    from lapcam_nodes.core.camera import CameraModel
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.core.params import config, resolve_path
    from lapcam_nodes.description import RobotConfig
    from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams
    from sim.expert import ExpertOperator, ExpertParams, Observation, expert_controller, horizon_roll
    from sim.effects import LensContamination, SmokeEffect
    from sim.procedures import ProcedureConfig, build_script
    from sim.procedures import ScriptGeometry as _Geom, apply_deformation as _apply_deformation
    from sim.world import SimWorld, WorldConfig

    import torch
    torch.set_num_threads(1)
    name = arm
    if "@" in arm:                      # "full@0.8": the predictor arm with min_axis_prob 0.8
        arm, th = arm.split("@", 1)
        min_axis_prob = float(th)
    cfg = ProcedureConfig(duration=duration, width=width, height=height, fps=fps, tasks=TASKS, write_images=False)
    robot = config(RobotConfig, "robot.yaml")
    cam = config(CameraModel, "camera.yaml").scaled(width, height)
    world = SimWorld(WorldConfig.from_yaml(camera=cam, scenario="dwell", seed=int(seed),
                                           tissue_seed=1000 + int(seed) % 997, second_instrument=True,
                                           tissue_detail=cfg.tissue_detail, texture_size=int(cfg.texture_size)))
    wall0 = time.perf_counter()
    try:
        T0 = world.camera_pose_matrix()
        ex = T0[:2, 0] / np.linalg.norm(T0[:2, 0])
        ey = T0[:2, 1] / np.linalg.norm(T0[:2, 1])
        geom = _Geom(world.anchor.copy(), world.tissue.height, world.port.copy(), world.port2.copy(), ex, ey)
        script = build_script(int(seed), geom, cfg)
        world.set_tool_path(script.primary)
        world.set_second_tool_path(script.secondary)
        smoke = SmokeEffect(script.puffs, width, height)
        lens = LensContamination(script.splatters, width, height)
        ep = ExpertParams.sample(int(seed))
        s_u = ep.step_frac * width
        # full+reactive: the controller in baseline mode (arbitrate): the predictor's non-zero
        # directions drive, a predicted zero leaves the view to the reactive baseline
        mode = "baseline" if arm in ("reactive", "full+reactive") else "predictor"
        settings = dict(mode=mode, rate_hz=control_hz, s_u=s_u, s_v=s_u, s_z_mm=ep.s_z_mm,
                        **({"k_lambda": ep.k_lambda} if arm == "expert" else {}))
        ctl = expert_controller(cam, asdict(robot), **{**settings, **(overrides or {})})   # overrides win
        params = ctl.p
        hand_kin = ScopeKinematics(str(resolve_path(robot.urdf_path)), robot.joint_names)
        tracker = ToolTipTracker(TrackerParams())
        operator, predictor, human = None, None, None
        lateral = float(params.gains.k_f[0]) * s_u
        if arm == "expert":
            operator = ExpertOperator(ep, width, height, robot.scope_length, lateral_speed_px=lateral,
                                      lambda_max=float(params.limits.lam_max))
        elif arm == "human":
            from sim.assistant_model import AssistantParams, HumanAssistant

            human = HumanAssistant(ep, AssistantParams(seed=int(seed)), width, height, robot.scope_length,
                                   lateral, float(params.limits.lam_max))
            operator = human
        elif arm in ("full", "full+reactive"):
            from lapcam_nodes.core.predictor import Predictor, PredictorSettings

            ps = PredictorSettings(model_path=model_path, quantize=quantize)
            if min_axis_prob is not None:
                ps.min_axis_prob = float(min_axis_prob)
            predictor = Predictor(ps, root=root)
            if predictor.error:
                raise RuntimeError(predictor.error)
        names = list(robot.joint_names)
        roll0 = horizon_roll(T0[:3, :3])
        dt = 1.0 / control_hz
        decide_every = int(round(control_hz / 10.0))
        next_frame = 0.0
        rgb = None
        rec = {k: [] for k in ("t", "uv", "in", "cam", "z", "zdes", "lam", "task")}
        grays, lat, strategies, zeros = [], [], [], 0
        z_des = {"close": 1e-3 * ep.z_close_mm, "mid": 1e-3 * ep.z_mid_mm, "wide": 1e-3 * ep.z_wide_mm}
        for i in range(int(round(duration * control_hz))):
            t = i * dt
            q = world.q
            ctl.set_joint_state(t, names, q)
            frame = t + 1e-9 >= next_frame
            decide = i % decide_every == 0
            if frame or decide:
                tr = world.truth()
                T = world.camera_pose_matrix()
            if frame:
                next_frame += 1.0 / fps
                img, _, mask = world.render_with_labels()
                for path in (script.primary, script.secondary):
                    if path is script.secondary and not tr.second_present:
                        continue
                    ia = path.interaction(t)
                    if ia is not None:
                        img = _apply_deformation(img, mask, ia, T, cam)
                rgb = lens.apply(smoke.apply(img, t), t)
                ctl.set_image(t, width, height)
                if arm in ("full", "full+reactive", "reactive"):
                    det = tracker.update(rgb, t)
                    ctl.set_tool(t, det.visible, det.u if det.visible else math.nan,
                                 det.v if det.visible else math.nan, det.confidence)
                else:
                    vis = bool(tr.tip_in_view)
                    ctl.set_tool(t, vis, float(tr.tip_uv[0]) if vis else math.nan,
                                 float(tr.tip_uv[1]) if vis else math.nan, 1.0 if vis else 0.0)
                tk = script.task_at(t)
                rec["t"].append(t)
                rec["uv"].append(tr.tip_uv.tolist())
                rec["in"].append(bool(tr.tip_in_view))
                rec["cam"].append(T[:3, 3].tolist())
                rec["z"].append(world.working_distance())
                rec["zdes"].append(z_des[tk.distance])
                rec["lam"].append(tr.lambda_ratio)
                rec["task"].append(tk.t0)
                grays.append(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
            if decide and predictor is not None and rgb is not None:
                p = predictor.predict(rgb)
                lat.append(p.latency_ms)
                strategies.append(p.strategy_name)
                zeros += int(p.du == 0 and p.dv == 0 and p.dz == 0)
                ctl.set_direction(t, p.du, p.dv, p.dz, "predictor", ttl=0.3, strategy=p.strategy_name)
            elif decide and operator is not None:
                tk = script.task_at(t)
                site = np.array([tk.site[0], tk.site[1], float(world.tissue.height(*tk.site))])
                pc = T[:3, :3].T @ (site - T[:3, 3])
                roll = math.degrees(math.remainder(horizon_roll(T[:3, :3]) - roll0, 2 * math.pi))
                ob = Observation(
                    t=t, uv1=tr.tip_uv.copy() if tr.tip_in_view else None, present1=tr.tool_present,
                    uv2=tr.second_tip_uv.copy() if tr.second_tip_in_view else None, present2=tr.second_present,
                    z=world.working_distance(), lam=tr.lambda_ratio, roll_deg=roll, smoke=smoke.density(t),
                    contaminated=lens.any_active(t), task=tk.kind, distance=tk.distance,
                    site_uv=cam.project(pc) if pc[2] > 1e-3 else None, two_tools=tk.two_tools)
                cmd = operator.update(t, ob, tr.lambda_ratio)
                if arm == "expert":
                    ctl.set_direction(t, cmd.du, cmd.dv, cmd.dz, "expert", ttl=0.25, strategy=cmd.strategy,
                                      droll=cmd.droll)
                else:
                    ctl.set_direction(t, cmd.du, cmd.dv, cmd.dz, "teleop", ttl=0.25, strategy=cmd.strategy,
                                      droll=cmd.droll)
            out = ctl.step(t)
            qdot = out.qdot
            if human is not None:
                qdot = qdot + human.hand_qdot(t, hand_kin, q, float(tr.lambda_ratio))
            world.step(dt, qdot)
    finally:
        world.close()
    res = {k: np.asarray(v) for k, v in rec.items()}
    m = metrics(res, grays, cam, width, robot.scope_length)
    m.update(seed=seed, arm=name, min_axis_prob=min_axis_prob, wall_s=round(time.perf_counter() - wall0, 1), frames=len(grays))
    if strategies:
        m["strategy_share"] = {k: round(v / len(strategies), 3) for k, v in sorted(Counter(strategies).items())}
        m["predicted_zero_share"] = round(zeros / len(strategies), 3)
    if lat:
        m["predictor_latency_ms_p50"] = float(np.percentile(lat, 50))
        m["predictor_latency_ms_p99"] = float(np.percentile(lat, 99))
    m["trace"] = {"t": res["t"][::3].round(3).tolist(), "err": _err(res, cam)[::3].round(1).tolist(),
                  "z": res["z"][::3].round(4).tolist(), "zdes": res["zdes"][::3].round(4).tolist()}
    return m


def _err(res: dict, cam) -> np.ndarray:
    c = np.array([cam.K[0, 2], cam.K[1, 2]])
    e = np.linalg.norm(res["uv"] - c, axis=1)
    return np.where(res["in"], e, np.nan)


def metrics(res: dict, grays: list, cam, width: int, scope_length: float) -> dict:
    from offline import metrics as M

    c = np.array([cam.K[0, 2], cam.K[1, 2]])
    uv = np.where(res["in"][:, None], res["uv"], np.nan)
    e_cen = M.centering_error(uv, np.tile(c, (len(uv), 1)))
    S = M.image_shaking(grays).S
    err = _err(res, cam)
    ttt = []
    thr = 0.1 * width
    off = ~(np.nan_to_num(err, nan=np.inf) < thr)        # off target (or tip lost)
    for i in np.nonzero(off & ~np.r_[False, off[:-1]])[0]:   # each time the tip leaves the target zone
        v = M.time_to_target(res["t"][i:], err[i:], threshold_px=thr, hold_s=0.5)
        ttt.append(float(v))                              # back on target for 0.5 s (NaN: never)
    ttt = np.array(ttt)
    d = M.depth_error(res["z"], res["zdes"])
    R = M.high_frequency_ratio(res["t"], res["cam"])
    J = M.pose_jitter(res["t"], res["cam"])
    return {"e_cen_px": float(e_cen), "S_px": float(S), "time_to_target_s": float(np.nanmean(ttt)) if
            np.isfinite(ttt).any() else math.nan, "targets_reached": f"{int(np.isfinite(ttt).sum())}/{len(ttt)}",
            "e_depth_mm": 1e3 * float(d.abs), "e_depth_rel": float(d.rel),
            "R_paper": float(np.mean(R.paper)), "R_mean_removed": float(np.nanmean(R.mean_removed)),
            "J_m_s": float(J.J), "tip_in_view": float(M.fraction_in_view(res["in"]))}


