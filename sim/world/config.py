"""What a SimWorld is built from: robot, camera and scene settings, read from config/ like the nodes.

Why a dataclass over the ROS parameter files: the sim must build the same arm, trocar and
camera the controller is configured with (config/robot.yaml, config/camera.yaml), while
tests and the procedure generator override single fields without writing YAML.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from sim import textures
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.params import REPO_ROOT
from lapcam_nodes.description import DEFAULT_URDF, JOINT_NAMES, URDF_30DEG, ScopeGeometry, write_urdf

DEFAULT_ROBOT_YAML = REPO_ROOT / "config" / "robot.yaml"
DEFAULT_CAMERA_YAML = REPO_ROOT / "config" / "camera.yaml"
_PREBUILT_URDF = {0.0: DEFAULT_URDF, 30.0: URDF_30DEG}


@dataclass
class WorldConfig:
    """Everything needed to build a SimWorld (defaults = config/robot.yaml, camera.yaml)."""

    urdf_path: str | None = None              # None: the URDF matching view_angle_deg/scope_length
    joint_names: tuple[str, ...] = JOINT_NAMES
    initial_q: tuple[float, ...] = (0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0)
    trocar_xyz: tuple[float, float, float] = (0.65, 0.0, 0.15)
    lambda_initial: float = 0.55
    scope_length: float = 0.38
    camera: CameraModel = field(default_factory=CameraModel)
    scenario: str = "sweep"
    seed: int = 0
    view_angle_deg: float = 0.0
    # Frames (config/robot.yaml names).
    scope_base_frame: str = "scope_base"
    scope_tip_frame: str = "scope_tip"
    camera_frame: str = "camera_optical"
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
        if abs(self.scope_length - 0.38) < 1e-12 and va in _PREBUILT_URDF:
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
        rp = _ros_params(robot_yaml or DEFAULT_ROBOT_YAML)
        cp = _ros_params(camera_yaml or DEFAULT_CAMERA_YAML)
        kw: dict[str, Any] = {"camera": CameraModel.from_params(cp)}
        if "urdf_path" in rp:
            kw["urdf_path"] = str(rp["urdf_path"])
        if "joint_names" in rp:
            kw["joint_names"] = tuple(str(n) for n in rp["joint_names"])
        if "initial_joint_positions" in rp:
            kw["initial_q"] = tuple(float(v) for v in rp["initial_joint_positions"])
        if "trocar_xyz" in rp:
            kw["trocar_xyz"] = tuple(float(v) for v in rp["trocar_xyz"])
        for key in ("lambda_initial", "scope_length", "view_angle_deg"):
            if key in rp:
                kw[key] = float(rp[key])
        for key, name in (("scope_base_frame", "scope_base_frame"), ("scope_tip_frame", "scope_tip_frame"),
                          ("camera_frame", "camera_frame")):
            if key in rp:
                kw[name] = str(rp[key])
        if "view_angle_deg" in overrides and "urdf_path" not in overrides:
            kw["urdf_path"] = None
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise TypeError(f"unknown WorldConfig fields: {sorted(unknown)}")
        kw.update(overrides)
        return cls(**kw)


def _ros_params(path: str | Path) -> dict[str, Any]:
    import yaml

    with open(path) as fh:
        doc = yaml.safe_load(fh) or {}
    for node in doc.values():  # "/**" or a node name
        if isinstance(node, Mapping) and "ros__parameters" in node:
            return dict(node["ros__parameters"])
    return dict(doc)
