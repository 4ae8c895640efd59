"""The closed loop in one process, without DDS: SimWorld -> tracker -> ControllerCore.

The same cores the nodes wrap, stepped in lockstep (100 Hz control, 30 Hz camera).
It is the fast, deterministic regression of the whole loop; the DDS stack
(scripts/sim_stack.sh) is the real thing. Ground truth is read for evaluation only.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import yaml

from lapcam_nodes.common import resolve_path
from lapcam_nodes.core.controller import ControllerCore, ControllerParams
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams
from sim.camera_model import CameraModel
from sim.world import SimWorld, WorldConfig


@dataclass
class LoopResult:
    t: np.ndarray                 # frame times (s)
    tip_in_view: np.ndarray       # truth, per frame
    tip_uv: np.ndarray            # truth, per frame
    detected_uv: np.ndarray       # tracker (NaN when not detected)
    rcm_error_mm: np.ndarray      # truth, per frame
    modes: np.ndarray             # controller mode per cycle
    qp_violation: np.ndarray      # filter's own check per cycle
    camera_xyz: np.ndarray        # truth, per frame
    extra: dict = field(default_factory=dict)


def run_closed_loop(duration: float, width: int = 320, height: int = 240, scenario: str = "sweep",
                    seed: int = 0, params: ControllerParams | None = None,
                    robot_yaml: str = "config/robot.yaml", camera_rate: float = 30.0) -> LoopResult:
    robot = yaml.safe_load(resolve_path(robot_yaml).read_text())["/**"]["ros__parameters"]
    cam = CameraModel(width, height)
    world = SimWorld(WorldConfig.from_yaml(resolve_path(robot_yaml), None, camera=cam, scenario=scenario,
                                           seed=seed))
    kin = ScopeKinematics(robot["urdf_path"], robot["joint_names"])
    ctl = ControllerCore(params or ControllerParams(), kin, cam.K, (width, height), np.array(robot["trocar_xyz"]),
                         robot["scope_length"], robot["lambda_initial"])
    tracker = ToolTipTracker(TrackerParams())
    dt = 1.0 / ctl.p.rate_hz
    rows, modes, viol = [], [], []
    next_frame = 0.0
    try:
        while world.t < duration - 1e-9:
            t = world.t
            ctl.set_joint_state(t, robot["joint_names"], world.q)
            if t + 1e-9 >= next_frame:
                next_frame += 1.0 / camera_rate
                det = tracker.update(world.render(), t)
                ctl.set_image(t, width, height)
                ctl.set_tool(t, det.visible, det.u if det.visible else np.nan,
                             det.v if det.visible else np.nan, det.confidence)
                tr = world.truth()
                uv = (det.u, det.v) if det.visible else (np.nan, np.nan)
                rows.append((t, tr.tip_in_view, *tr.tip_uv, *uv, tr.rcm_error_mm, *tr.camera_pose[0]))
            out = ctl.step(t)
            modes.append(out.mode)
            viol.append(out.qp_max_violation)
            world.step(dt, out.qdot)
    finally:
        world.close()
    a = np.array(rows, dtype=float)
    return LoopResult(a[:, 0], a[:, 1].astype(bool), a[:, 2:4], a[:, 4:6], a[:, 6], np.array(modes),
                      np.array(viol), a[:, 7:10])
