"""The closed loop in one process, without DDS: SimWorld -> tracker -> ControllerCore.

The same cores the nodes wrap, stepped in lockstep (100 Hz control, 30 Hz camera).
It is the fast, deterministic regression of the whole loop; the DDS stack
(scripts/sim_stack.sh) is the real thing. Ground truth is read for evaluation only.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
import yaml

from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.cleaning import CleaningParams
from lapcam_nodes.core.controller import ControllerParams, controller_from_params
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.lens_cleaning import LensCleaningCore
from lapcam_nodes.core.params import resolve_path, ros_params
from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams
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
    camera_quat: np.ndarray       # truth, per frame (xyzw)
    cleaning_state: np.ndarray    # supervisor state per frame (0 = IDLE) when cleaning runs
    quality_level: np.ndarray     # view-quality level per frame when cleaning runs
    extra: dict = field(default_factory=dict)


def configured_camera(width: int, height: int, camera_yaml: str = "config/camera.yaml") -> CameraModel:
    """config/camera.yaml's model at width x height (what the node uses before a CameraInfo)."""
    return CameraModel.from_params(ros_params(resolve_path(camera_yaml))).scaled(width, height)


def run_closed_loop(duration: float, width: int = 320, height: int = 240, scenario: str = "sweep",
                    seed: int = 0, params: ControllerParams | Mapping[str, Any] | None = None,
                    controller_yaml: str = "config/controller.yaml",
                    robot_yaml: str = "config/robot.yaml", camera_rate: float = 30.0,
                    image_filter: Callable[[np.ndarray, float, int], np.ndarray] | None = None,
                    cleaning: CleaningParams | None = None, camera: CameraModel | None = None) -> LoopResult:
    """``image_filter(rgb, t, cleaning_state)`` post-processes each frame (smoke, lens
    contamination, ...); ``cleaning`` runs the view-quality monitor and the lens-cleaning
    supervisor on the filtered frames, and the controller obeys it as the node does.

    ``params``: ControllerParams, or flat parameters over config/controller.yaml's (None: the file
    alone, what the node runs with). ``camera``: the scope's true camera (default: config/camera.yaml
    at width x height); the world renders with it and each frame's CameraInfo carries its K, so the
    controller starts on the configured camera and switches to this one, as the node does."""
    robot = ros_params(resolve_path(robot_yaml))
    if params is None or not isinstance(params, ControllerParams):
        params = {**ros_params(resolve_path(controller_yaml)), **(params or {})}
    configured = configured_camera(width, height)
    cam = camera if camera is not None else configured
    if (cam.width, cam.height) != (width, height):
        raise ValueError(f"camera is {cam.width}x{cam.height}, the loop runs at {width}x{height}")
    world = SimWorld(WorldConfig.from_yaml(resolve_path(robot_yaml), None, camera=cam, scenario=scenario,
                                           seed=seed))
    ctl = controller_from_params(params, robot, configured)
    tracker = ToolTipTracker(TrackerParams())
    cleaner = (LensCleaningCore(cleaning, ScopeKinematics(robot["urdf_path"], robot["joint_names"]),
                                robot["trocar_xyz"]) if cleaning is not None else None)
    state, level = 0, 0
    dt = 1.0 / ctl.p.rate_hz
    rows, modes, viol = [], [], []
    next_frame = 0.0
    try:
        while world.t < duration - 1e-9:
            t = world.t
            ctl.set_joint_state(t, robot["joint_names"], world.q)
            if t + 1e-9 >= next_frame:
                next_frame += 1.0 / camera_rate
                rgb = world.render()
                if image_filter is not None:
                    rgb = image_filter(rgb, t, state)
                det = tracker.update(rgb, t)
                if cleaner is not None:
                    level = int(cleaner.observe(rgb, t).level)
                    c = cleaner.update(t, world.q)
                    state = c.state
                    ctl.set_cleaning_state(c.state, c.lambda_target, c.joint_target, c.reason)
                ctl.set_camera_info(t, cam.K.ravel(), width, height)
                ctl.set_tool(t, det.visible, det.u if det.visible else np.nan,
                             det.v if det.visible else np.nan, det.confidence)
                tr = world.truth()
                uv = (det.u, det.v) if det.visible else (np.nan, np.nan)
                rows.append((t, tr.tip_in_view, *tr.tip_uv, *uv, tr.rcm_error_mm, *tr.camera_pose[0],
                             *tr.camera_pose[1], state, level))
            out = ctl.step(t)
            modes.append(out.mode)
            viol.append(out.qp_max_violation)
            world.step(dt, out.qdot)
    finally:
        world.close()
    a = np.array(rows, dtype=float)
    return LoopResult(a[:, 0], a[:, 1].astype(bool), a[:, 2:4], a[:, 4:6], a[:, 6], np.array(modes),
                      np.array(viol), a[:, 7:10], a[:, 10:14], a[:, 14].astype(int), a[:, 15].astype(int),
                      extra={"principal_point": cam.principal_point.tolist(), "camera_in_force": ctl.camera_source})


def main(argv=None) -> int:
    """python -m sim.closed_loop [--duration 60] [--size 320x240] [--scenario sweep] [--cx-offset PX]
    [--set key=value ...]"""
    import argparse

    ap = argparse.ArgumentParser(description="the closed loop in one process, with a summary")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--scenario", default="sweep")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a controller parameter (config/controller.yaml names)")
    ap.add_argument("--cx-offset", type=float, default=0.0, metavar="PX",
                    help="the scope's principal point this far right of the image centre (CameraInfo K)")
    ap.add_argument("--cy-offset", type=float, default=0.0, metavar="PX", help="... and this far down")
    a = ap.parse_args(argv)
    w, h = (int(x) for x in a.size.split("x"))
    overrides = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        overrides[k] = yaml.safe_load(v)
    ControllerParams.from_flat(overrides, strict=True)   # a typo in --set must not pass silently
    cam = configured_camera(w, h)
    cam = dataclasses.replace(cam, cx=cam.cx + a.cx_offset, cy=cam.cy + a.cy_offset)
    r = run_closed_loop(a.duration, w, h, a.scenario, a.seed, params=overrides, camera=cam)
    err = np.linalg.norm(r.tip_uv[r.tip_in_view] - cam.principal_point, axis=1)
    err_c = np.linalg.norm(r.tip_uv[r.tip_in_view] - [w / 2, h / 2], axis=1)
    print(f"{a.scenario} {a.duration:.0f} s at {w}x{h} {' '.join(a.set)}: tip in view {100 * r.tip_in_view.mean():.1f} %, "
          f"e_cen {err.mean():.1f} px from the principal point ({cam.cx:.1f}, {cam.cy:.1f}) "
          f"[{err_c.mean():.1f} px from the image centre], RCM max {r.rcm_error_mm.max():.3f} mm, "
          f"camera z range {1000 * np.ptp(r.camera_xyz[:, 2]):.1f} mm, filter max violation {r.qp_violation.max():.2e}; "
          f"controller camera: {r.extra['camera_in_force']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
