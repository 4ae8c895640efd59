"""Play one procedure: the world, the expert and its ControllerCore at the control rate, the bag.

Why the runner writes the bag itself (lapcam_nodes.bag.BagWriter, deterministic CDR) and
not through DDS and the recorder: a procedure must be a pure function of its seed. Sim time
from 0 is every stamp, nothing reads the wall clock, frames are taken at the control tick at
or after each k/fps, and chunks are cut by size only, so one seed gives a byte-identical bag.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from rclpy.qos import qos_profile_sensor_data

from lapcam_nodes.bag import BagWriter
from lapcam_nodes.bag.cdr import cdr_camera_info, cdr_image_rgb8, cdr_joint_state
from lapcam_nodes.bag.writer import qos_from_rclpy
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.params import config
from lapcam_nodes.description import RobotConfig
from sim.effects import LensContamination, SmokeEffect
from sim.expert import ExpertOperator, ExpertParams, Observation, expert_controller, horizon_roll
from sim.procedures.config import ProcedureConfig
from sim.procedures.frames import compose_frame, scope_out_fade
from sim.procedures.script import ProcedureScript, ScriptGeometry, build_script
from sim.procedures.sidecar import FrameLog, build_truth, write_truth
from sim.world import SimWorld, Truth, WorldConfig

FRAME_ID = "camera_optical"


@dataclass
class ProcedureResult:
    """What the generator CLI reports per procedure (the sidecar is also on disk beside the bag)."""

    bag: Path
    truth: dict
    wall_s: float
    frames: int


class _View(NamedTuple):
    """What the expert and the camera see at one control tick (frames and decisions share it)."""

    truth: Truth
    T: np.ndarray        # camera pose in the world
    z: float             # working distance (m)
    roll: float          # horizon roll from home (degrees)
    lam: float           # penetration ratio
    fade: float          # scope-out fade


def _script_geometry(world: SimWorld, T0: np.ndarray) -> ScriptGeometry:
    ex = T0[:2, 0] / np.linalg.norm(T0[:2, 0])
    ey = T0[:2, 1] / np.linalg.norm(T0[:2, 1])
    return ScriptGeometry(world.anchor.copy(), world.tissue.height, world.port.copy(), world.port2.copy(), ex, ey)


def _expert_params(seed: int, overrides: dict) -> ExpertParams:
    ep = ExpertParams.sample(int(seed))
    for k, v in overrides.items():
        if not hasattr(ep, k):
            raise TypeError(f"unknown ExpertParams field {k!r}")
        setattr(ep, k, type(getattr(ep, k))(v))
    return ep


def _open_bag(bag_dir: Path) -> BagWriter:
    bag = BagWriter(bag_dir, flush_interval_s=None, chunk_size=4 * 1024 * 1024)
    sensor = [qos_from_rclpy(qos_profile_sensor_data)]
    bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image", sensor)
    bag.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo", sensor)
    bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", sensor)
    return bag


def _observe(world: SimWorld, expert: ExpertOperator, roll0: float) -> _View:
    tr = world.truth()
    T = world.camera_pose_matrix()
    z = world.working_distance()
    roll = math.degrees(math.remainder(horizon_roll(T[:3, :3]) - roll0, 2 * math.pi))
    lam = tr.lambda_ratio
    return _View(tr, T, z, roll, lam, scope_out_fade(expert.mode, expert.lambda_clean, lam))


def _observation(t: float, v: _View, world: SimWorld, script: ProcedureScript, cam: CameraModel,
                 smoke: SmokeEffect, lens: LensContamination) -> Observation:
    """The expert's privileged view: true tips, working distance, effects and the current task's site."""
    tr, T = v.truth, v.T
    tk = script.task_at(t)
    site = np.array([tk.site[0], tk.site[1], float(world.tissue.height(*tk.site))])
    pc = T[:3, :3].T @ (site - T[:3, 3])
    site_uv = cam.project(pc) if pc[2] > 1e-3 else None
    return Observation(
        t=t, uv1=tr.tip_uv.copy() if tr.tip_in_view else None, present1=tr.tool_present,
        uv2=tr.second_tip_uv.copy() if tr.second_tip_in_view else None, present2=tr.second_present,
        z=v.z, lam=v.lam, roll_deg=v.roll, smoke=smoke.density(t), contaminated=lens.any_active(t),
        task=tk.kind, distance=tk.distance, site_uv=site_uv, two_tools=tk.two_tools)


def run_procedure(seed: int, out_dir: str | Path, cfg: ProcedureConfig | None = None,
                  name: str | None = None) -> ProcedureResult:
    """Simulate one procedure and write its bag folder ``out_dir/name`` plus ``truth.json``."""
    cfg = cfg or ProcedureConfig()
    wall0 = time.perf_counter()
    name = name or f"proc_{int(seed):04d}"
    bag_dir = Path(out_dir) / name
    robot = config(RobotConfig, "robot.yaml")
    cam = config(CameraModel, "camera.yaml").scaled(cfg.width, cfg.height)
    tissue_seed = int(cfg.tissue_seed if cfg.tissue_seed is not None else 1000 + int(seed) % 997)
    world = SimWorld(WorldConfig.from_yaml(camera=cam, scenario="dwell", seed=int(seed), tissue_seed=tissue_seed,
                                           second_instrument=True, tissue_detail=cfg.tissue_detail,
                                           texture_size=int(cfg.texture_size)))
    log = FrameLog()
    try:
        T0 = world.camera_pose_matrix()
        script = build_script(int(seed), _script_geometry(world, T0), cfg)
        world.set_tool_path(script.primary)
        world.set_second_tool_path(script.secondary)
        smoke = SmokeEffect(script.puffs, cfg.width, cfg.height)
        lens = LensContamination(script.splatters, cfg.width, cfg.height)

        ep = _expert_params(seed, cfg.expert_overrides)
        s_u = ep.step_frac * cfg.width
        ctl = expert_controller(cam, asdict(robot), rate_hz=cfg.control_hz, s_u=s_u, s_v=s_u, s_z_mm=ep.s_z_mm,
                                k_lambda=ep.k_lambda)
        params = ctl.p
        expert = ExpertOperator(ep, cfg.width, cfg.height, robot.scope_length,
                                lateral_speed_px=float(params.gains.k_f[0]) * s_u,
                                lambda_max=float(params.limits.lam_max))
        names = list(robot.joint_names)
        roll0 = horizon_roll(T0[:3, :3])
        bag = _open_bag(bag_dir)

        dt = 1.0 / cfg.control_hz
        n_steps = int(round(cfg.duration * cfg.control_hz))
        decide_every = max(1, int(round(cfg.control_hz / ep.decision_hz)))
        next_frame = 0.0
        for i in range(n_steps):
            t = i * dt
            t_ns = int(round(t * 1e9))
            q = world.q
            ctl.set_joint_state(t, names, q)
            bag.write("/joint_states", cdr_joint_state(t_ns, names, q, world.qdot), t_ns)
            frame = t + 1e-9 >= next_frame
            decide = i % decide_every == 0
            if frame or decide:
                v = _observe(world, expert, roll0)
            if frame:
                next_frame += 1.0 / cfg.fps
                tr = v.truth
                img = compose_frame(world, script, tr.second_present, v.T, cam, smoke, lens, v.fade, t)
                if cfg.write_images:
                    bag.write("/camera/image_raw", cdr_image_rgb8(t_ns, FRAME_ID, img), t_ns)
                    bag.write("/camera/camera_info", cdr_camera_info(t_ns, FRAME_ID, cam.K, cfg.width, cfg.height),
                              t_ns)
                ctl.set_image(t, cfg.width, cfg.height)
                vis = tr.tip_in_view and v.fade < 0.5
                ctl.set_tool(t, vis, float(tr.tip_uv[0]) if vis else math.nan,
                             float(tr.tip_uv[1]) if vis else math.nan, 1.0 if vis else 0.0)
                log.add(t, v.z, v.lam, v.roll, tr, smoke.density(t),
                        float(lens.coverage_map(t).mean()) if lens.any_active(t) else 0.0, v.fade, v.T)
            if decide:
                cmd = expert.update(t, _observation(t, v, world, script, cam, smoke, lens), v.lam)
                if expert.request_clean:
                    lens.clean(t)
                    expert.request_clean = False
                ctl.p.s_z_mm = ep.withdraw_s_z_mm if cmd.strategy == "contamination_withdrawal" else ep.s_z_mm
                ctl.set_direction(t, cmd.du, cmd.dv, cmd.dz, "expert", ttl=0.25, strategy=cmd.strategy,
                                  droll=cmd.droll)
            out = ctl.step(t)
            world.step(dt, out.qdot)
        bag.close()
    finally:
        world.close()

    truth = build_truth(seed, cfg, script, log, expert, ep, params.gains.k_f, s_u, tissue_seed, cam.K, wall0)
    write_truth(bag_dir, truth)
    return ProcedureResult(bag_dir, truth, time.perf_counter() - wall0, len(log.t))
