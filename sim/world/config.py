"""What a SimWorld is built from: robot, camera and scene settings, read from config/ like the nodes.

Why a dataclass over the ROS parameter files: the sim must build the same arm, trocar and
camera the controller is configured with (config/robot.yaml, config/camera.yaml), while
tests and the procedure generator override single fields without writing YAML.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sim import textures
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.params import REPO_ROOT, from_flat, ros_params
from lapcam_nodes.description import DEFAULT_URDF, SCOPE_LENGTH, URDF_30DEG, RobotConfig, ScopeGeometry, write_urdf

DEFAULT_ROBOT_YAML = REPO_ROOT / "config" / "robot.yaml"
DEFAULT_CAMERA_YAML = REPO_ROOT / "config" / "camera.yaml"
_PREBUILT_URDF = {0.0: DEFAULT_URDF, 30.0: URDF_30DEG}
_ROBOT = RobotConfig()       # the one default of the arm, scope and trocar


@dataclass
class WorldConfig:
    """Everything needed to build a SimWorld (robot and camera defaults: RobotConfig, CameraModel)."""

    urdf_path: str | None = None              # None: the URDF matching view_angle_deg/scope_length
    joint_names: tuple[str, ...] = _ROBOT.joint_names
    initial_q: tuple[float, ...] = _ROBOT.initial_joint_positions
    trocar_xyz: tuple[float, float, float] = _ROBOT.trocar_xyz
    lambda_initial: float = _ROBOT.lambda_initial
    scope_length: float = _ROBOT.scope_length
    camera: CameraModel = field(default_factory=CameraModel)
    scenario: str = "sweep"
    seed: int = 0
    view_angle_deg: float = 0.0
    # Frames (config/robot.yaml names).
    scope_base_frame: str = _ROBOT.scope_base_frame
    scope_tip_frame: str = _ROBOT.scope_tip_frame
    camera_frame: str = _ROBOT.camera_frame
    # Scene.
    tissue_z: float = -0.085                  # base plane of the tissue (m, world z)
    tissue_seed: int = 0                      # organ layout and texture (independent of the path seed)
    tissue_half_size: float = 0.2             # m, tissue patch half width around the view centre
    tissue_grid: int = 100                    # cells per side of the tissue mesh
    texture_size: int = 2048                  # texels per side (0.2 mm/texel)
    wall_thickness: float = 0.02
    port_offset_xy: tuple[float, float] = (0.035, 0.15)  # instrument port, from the view centre (m)
    scenario_duration: float | None = None    # minimum scenario length (s), None: its default
    second_instrument: bool = False           # build the second instrument (and its port hole) at start
    second_port_offset_xy: tuple[float, float] = (0.08, -0.13)  # its port, from the view centre (m)
    light_falloff: bool = True                # endoscope-like light: near is bright, vignetting
    tissue_detail: float = 0.0                # fine mucosal grain amplitude (TissueSurface.texture_rgb); 0: off

    def resolved_urdf(self) -> Path:
        """Absolute URDF path; generated into the cache for non-standard scopes."""
        if self.urdf_path is not None:
            p = Path(self.urdf_path)
            return p if p.is_absolute() else REPO_ROOT / p
        va = float(self.view_angle_deg)
        if abs(self.scope_length - SCOPE_LENGTH) < 1e-12 and va in _PREBUILT_URDF:
            return _PREBUILT_URDF[va]
        key = textures.cache_key(kind="urdf", va=va, L=self.scope_length)
        return write_urdf(textures.cache_dir() / f"er7pro_scope_{key}.urdf",
                          ScopeGeometry(shaft_length=self.scope_length, view_angle_deg=va))

    @classmethod
    def from_yaml(cls, robot_yaml: str | Path | None = None, camera_yaml: str | Path | None = None,
                  **overrides: Any) -> "WorldConfig":
        """Read the ROS-params files (``/**: ros__parameters: {...}``), then apply overrides.

        If ``view_angle_deg`` is overridden but ``urdf_path`` is not, the URDF is
        chosen to match the view angle (the robot.yaml one is for the 0-degree scope).
        """
        rp = ros_params(robot_yaml or DEFAULT_ROBOT_YAML)
        robot = from_flat(RobotConfig, rp, strict=False)
        kw: dict[str, Any] = {
            "camera": from_flat(CameraModel, ros_params(camera_yaml or DEFAULT_CAMERA_YAML), strict=False),
            "joint_names": robot.joint_names, "initial_q": robot.initial_joint_positions,
            "trocar_xyz": robot.trocar_xyz, "lambda_initial": robot.lambda_initial,
            "scope_length": robot.scope_length, "scope_base_frame": robot.scope_base_frame,
            "scope_tip_frame": robot.scope_tip_frame, "camera_frame": robot.camera_frame}
        if "urdf_path" in rp:
            kw["urdf_path"] = robot.urdf_path
        if "view_angle_deg" in rp:       # not a robot setting: the sim node's (config/sim.yaml)
            kw["view_angle_deg"] = float(rp["view_angle_deg"])
        if "view_angle_deg" in overrides and "urdf_path" not in overrides:
            kw["urdf_path"] = None
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise TypeError(f"unknown WorldConfig fields: {sorted(unknown)}")
        kw.update(overrides)
        return cls(**kw)
