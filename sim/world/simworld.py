"""SimWorld: the arm with its scope camera, the scene and the instruments in one pybullet client.

Why one DIRECT client per world: no rclpy and no display here, and several worlds can live
in one process (tests, parallel procedures) without sharing state.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import pybullet as pb

from lapcam_nodes.core.camera import CameraModel
from sim.scenario import Scenario, make_scenario, second_tool_scenario
from sim.world import instrument
from sim.world.arm import Arm
from sim.world.config import WorldConfig
from sim.world.render import endoscope_light, render_raw
from sim.world.rotations import matrix_from_quat
from sim.world.scene import build_scene
from sim.world.tissue import TissueSurface
from sim.world.truth import Truth, tip_view, working_distance


def _axis_hit(T: np.ndarray, z: float) -> np.ndarray:
    """Where the z axis of pose T meets the plane of height z."""
    c, f = T[:3, 3], T[:3, 2]
    if f[2] > -1e-3:
        raise ValueError("home camera/scope does not look down at the tissue plane")
    return c + (z - c[2]) / f[2] * f


class SimWorld:
    """The simulated arm, scope camera and scene; see the package docstring."""

    def __init__(self, cfg: WorldConfig | None = None) -> None:
        self.cfg = cfg = cfg or WorldConfig()
        self.camera = cfg.camera
        self._cid = pb.connect(pb.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet could not connect (DIRECT)")
        self._closed = False
        try:
            self._build()
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        cfg, cid = self.cfg, self._cid
        self.arm = Arm(cid, cfg.resolved_urdf(), cfg.joint_names,
                       (cfg.scope_base_frame, cfg.scope_tip_frame, cfg.camera_frame))
        self._check_view_angle()
        self.arm.reset(cfg.initial_q)
        self.lower, self.upper, self.velocity_limits = self.arm.lower, self.arm.upper, self.arm.velocity_limits
        self._t = 0.0
        self.trocar = np.asarray(cfg.trocar_xyz, float)

        # View centre on tissue (scenario anchor): the home camera axis meets the tissue
        # base plane. The tissue patch is centred where the home *shaft* axis meets it,
        # so 0- and 30-degree scopes look at the same abdomen.
        self.anchor = _axis_hit(self.camera_pose_matrix(), cfg.tissue_z)
        p_t, q_t = self.link_pose(cfg.scope_tip_frame)
        T_tip = np.eye(4)
        T_tip[:3, :3], T_tip[:3, 3] = matrix_from_quat(q_t), p_t
        centre = _axis_hit(T_tip, cfg.tissue_z)
        self.tissue = TissueSurface(centre[:2], cfg.tissue_z, cfg.tissue_half_size, cfg.tissue_seed)
        self.port = np.array([self.anchor[0] + cfg.port_offset_xy[0], self.anchor[1] + cfg.port_offset_xy[1],
                              self.trocar[2]])
        self.port2 = np.array([self.anchor[0] + cfg.second_port_offset_xy[0],
                               self.anchor[1] + cfg.second_port_offset_xy[1], self.trocar[2]])
        self.second_path: Any = None
        self.second_bodies: instrument.Bodies | tuple[()] = ()
        self.scene = build_scene(cid, cfg, self.tissue, self.trocar, self.port, self.port2)
        self._instrument_vs = instrument.visual_shapes(cid)
        self.first_bodies = instrument.instrument_bodies(cid, self._instrument_vs)
        self.instrument_bodies: tuple[int, ...] = self.first_bodies
        self.scenario: Scenario = make_scenario(cfg.scenario, cfg.seed, self.anchor, self.tissue.height,
                                                cfg.scenario_duration)
        self.second_path = second_tool_scenario(cfg.scenario, cfg.seed, self.anchor, self.tissue.height,
                                                cfg.scenario_duration)
        if cfg.second_instrument or self.second_path is not None:
            self._build_second_instrument()
        self._update_instrument()

    def _check_view_angle(self) -> None:
        """The camera_optical tilt in the URDF must match cfg.view_angle_deg."""
        tip = self.link_pose(self.cfg.scope_tip_frame)[1]
        cam = self.link_pose(self.cfg.camera_frame)[1]
        zt, zc = matrix_from_quat(tip)[:, 2], matrix_from_quat(cam)[:, 2]
        ang = math.degrees(math.acos(float(np.clip(zt @ zc, -1, 1))))
        if abs(ang - abs(self.cfg.view_angle_deg)) > 0.1:
            raise ValueError(f"URDF camera is tilted {ang:.2f} deg but view_angle_deg = {self.cfg.view_angle_deg}")

    def _build_second_instrument(self) -> None:
        if self.second_bodies:
            return
        self.second_bodies = instrument.instrument_bodies(self._cid, self._instrument_vs)
        self.instrument_bodies = self.instrument_bodies + self.second_bodies
        if self.second_path is None:
            # Default path: parked just above the tissue, to the side of the view centre.
            self.second_path = instrument.StaticPath(
                np.array([self.anchor[0] - 0.01, self.anchor[1] - 0.025,
                          float(self.tissue.height(self.anchor[0] - 0.01, self.anchor[1] - 0.025)) + 0.004]))

    # ------------------------------------------------------------------ state
    @property
    def client_id(self) -> int:
        return self._cid

    @property
    def q(self) -> np.ndarray:
        return self.arm.q.copy()

    @property
    def qdot(self) -> np.ndarray:
        """Joint velocities actually applied in the last step (after clamping)."""
        return self.arm.qdot.copy()

    @property
    def t(self) -> float:
        return self._t

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.cfg.joint_names)

    @property
    def rejected_commands(self) -> int:
        return self.arm.rejected_commands

    @property
    def saturated_commands(self) -> int:
        return self.arm.saturated_commands

    def set_q(self, q: Sequence[float]) -> None:
        """Teleport the arm (clamped to the position limits); for tests and resets."""
        self.arm.set_q(q)

    def step(self, dt: float, qdot_cmd: Sequence[float] | None = None) -> np.ndarray:
        """Advance by dt seconds under a joint-velocity command; returns the applied qdot.

        Like a velocity-controlled arm: each joint's velocity is clipped to its URDF
        limit, positions stop at the URDF limits. A command containing NaN/inf, or of
        the wrong length, is replaced by zeros (the arm holds) and counted in
        ``rejected_commands``; ``None`` means "no command" (hold, not counted).
        """
        dt = float(dt)
        if not math.isfinite(dt) or dt < 0.0:
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        self.arm.step(dt, qdot_cmd)
        self._t += dt
        self._update_instrument()
        return self.arm.qdot.copy()

    # ------------------------------------------------------------------ instruments
    def tool_tip(self, t: float | None = None) -> np.ndarray:
        return self.scenario.tip_position(self._t if t is None else t)

    def set_tool_path(self, path: Any) -> None:
        """Replace the primary instrument's path (protocol: sim/world/instrument.py)."""
        if not (hasattr(path, "tip_position") and hasattr(path, "phase")):
            raise TypeError("a tool path needs tip_position(t) and phase(t)")
        self.scenario = path
        self._update_instrument()

    def set_second_tool_path(self, path: Any) -> None:
        """Give the second instrument a path (builds it if the config did not)."""
        if not hasattr(path, "tip_position"):
            raise TypeError("a tool path needs tip_position(t)")
        self.second_path = path
        self._build_second_instrument()
        self._update_instrument()

    def _update_instrument(self) -> None:
        t = self._t
        tip = self.tool_tip()
        self._tool_present = instrument.path_present(self.scenario, t)
        self._tip = tip
        self._tool_axis = instrument.pose_instrument(self._cid, self.first_bodies, tip, self.port,
                                                     instrument.path_jaw(self.scenario, t), self._tool_present)
        if self.second_bodies:
            tip2 = np.asarray(self.second_path.tip_position(t), float)
            self._second_present = instrument.path_present(self.second_path, t)
            self._tip2 = tip2
            instrument.pose_instrument(self._cid, self.second_bodies, tip2, self.port2,
                                       instrument.path_jaw(self.second_path, t), self._second_present)

    # ------------------------------------------------------------------ kinematics
    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), quaternion xyzw (4,)) of a URDF link frame in the world."""
        return self.arm.link_pose(name)

    def camera_pose_matrix(self) -> np.ndarray:
        """4x4 T_world_camera_optical."""
        p, q = self.link_pose(self.cfg.camera_frame)
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat(q)
        T[:3, 3] = p
        return T

    # ------------------------------------------------------------------ rendering
    def _light(self, rgb: np.ndarray, depth_m: np.ndarray, camera: CameraModel) -> np.ndarray:
        return endoscope_light(rgb, depth_m, camera) if self.cfg.light_falloff else np.ascontiguousarray(rgb)

    def render(self, camera: CameraModel | None = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 from camera_optical (``camera`` overrides the resolution)."""
        cam = camera or self.camera
        rgb, depth_m, _ = render_raw(self._cid, self.camera_pose_matrix(), cam, pb.ER_NO_SEGMENTATION_MASK)
        return self._light(rgb, depth_m, cam)

    def render_with_labels(self, camera: CameraModel | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb, depth along the optical axis in m (H, W) float32, instrument mask (H, W) bool)."""
        cam = camera or self.camera
        rgb, depth_m, seg = render_raw(self._cid, self.camera_pose_matrix(), cam, 0)
        seg = np.reshape(np.asarray(seg), (cam.height, cam.width))
        mask = np.isin(seg & ((1 << 24) - 1), np.array(self.instrument_bodies))
        return self._light(rgb, depth_m, cam), depth_m.astype(np.float32), mask

    # ------------------------------------------------------------------ truth
    def working_distance(self, max_range: float = 0.5) -> float:
        """Distance (m) along the optical axis from the lens to the tissue surface (image centre)."""
        return working_distance(self.camera_pose_matrix(), self.tissue, max_range)

    def truth(self) -> Truth:
        c, quat = self.link_pose(self.cfg.camera_frame)
        R = matrix_from_quat(quat)
        p_cam, uv, occluded, in_view = tip_view(self.camera, self.tissue, c, R, self._tip, self._tool_present)
        extra: dict[str, Any] = {"tool_present": self._tool_present}
        if self.second_bodies:
            _, uv2, _, in2 = tip_view(self.camera, self.tissue, c, R, self._tip2, self._second_present)
            extra.update(second_tip_world=self._tip2.copy(), second_tip_uv=uv2, second_tip_in_view=in2,
                         second_present=self._second_present)
        p_i, _ = self.link_pose(self.cfg.scope_base_frame)
        p_t, _ = self.link_pose(self.cfg.scope_tip_frame)
        d = p_t - p_i
        lam = float((self.trocar - p_i) @ d / (d @ d))
        rcm = p_i + lam * d
        return Truth(
            t=self._t, q=self.q, tool_tip_world=self._tip.copy(), tip_uv=uv, tip_in_view=in_view,
            tip_depth=float(p_cam[2]), tip_occluded=occluded, tool_axis_world=self._tool_axis.copy(),
            rcm_point=rcm, trocar=self.trocar.copy(), rcm_error_mm=float(np.linalg.norm(self.trocar - rcm) * 1e3),
            lambda_ratio=lam, camera_pose=(c.copy(), quat),
            camera_tissue_clearance=float(c[2] - self.tissue.height(c[0], c[1])),
            phase=self.scenario.phase(self._t), **extra)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        if not getattr(self, "_closed", True):
            self._closed = True
            try:
                pb.disconnect(physicsClientId=self._cid)
            except pb.error:
                pass

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
