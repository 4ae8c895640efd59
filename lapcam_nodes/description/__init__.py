"""URDF of the ROKAE xMate ER7 Pro with a rigid laparoscope on its flange.

Written from ROKAE's public kinematics (7 revolute joints, axes z y z y z y z,
origins stacked along z). Inertias in the public description are placeholders, so
each link gets a solid cylinder of plausible mass. Every link's inertial frame
coincides with its link frame: pybullet reports link poses at the inertial frame,
and this keeps pybullet and Pinocchio talking about the same points.

Frames the rest of lapcam relies on:
  ``flange``          end of joint 7 (tool flange)
  ``scope_base``      proximal end of the scope shaft, p_i in Appendix B
  ``scope_tip``       distal end of the shaft, p_{i+1}; z along the shaft
  ``camera_optical``  at the tip, z out of the lens, x right, y down (REP 103
                      optical convention); tilted by the view angle about x
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
#: m, p_i to p_{i+1}: the shaft of the shipped scope (the one place this number is written).
SCOPE_LENGTH = 0.38
# Joint origins along z (m), axes and limits (rad) from the public description.
_JOINT_Z = (0.0, 0.404, 0.23744, 0.15550, 0.22045, 0.14513, 0.25091)
_JOINT_AXIS = ("z", "y", "z", "y", "z", "y", "z")
_JOINT_LIMIT = (3.0527, 2.0933, 3.0527, 2.0933, 3.0527, 2.0933, 6.283)
_JOINT_VEL = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)  # rad/s, datasheet-like
_LINK_MASS = (4.0, 3.5, 3.0, 2.5, 2.0, 1.5, 1.0, 0.5)


@dataclass(frozen=True)
class ScopeGeometry:
    """Rigid laparoscope carried by the flange."""

    shaft_length: float = SCOPE_LENGTH
    shaft_radius: float = 0.005  # 10 mm scope
    adapter_length: float = 0.04  # m, flange to proximal end of the shaft
    view_angle_deg: float = 0.0   # 0 or 30 degree optics


def _inertia(mass: float, radius: float, length: float) -> str:
    ixx = mass * (3 * radius**2 + length**2) / 12.0
    izz = mass * radius**2 / 2.0
    return (f'<inertial><origin xyz="0 0 0"/><mass value="{mass:.4f}"/>'
            f'<inertia ixx="{ixx:.6f}" iyy="{ixx:.6f}" izz="{izz:.6f}" ixy="0" ixz="0" iyz="0"/></inertial>')


def _link(name: str, mass: float, radius: float, length: float, rgba: str = "0.85 0.85 0.88 1",
          visual_z: float | None = None) -> str:
    vis = ""
    if length > 0:
        z = length / 2 if visual_z is None else visual_z
        vis = (f'<visual><origin xyz="0 0 {z:.5f}"/><geometry><cylinder radius="{radius}" length="{length:.5f}"/>'
               f'</geometry><material name="{name}_mat"><color rgba="{rgba}"/></material></visual>')
    return f'<link name="{name}">{_inertia(mass, max(radius, 0.01), max(length, 0.01))}{vis}</link>'


def urdf_string(scope: ScopeGeometry = ScopeGeometry()) -> str:
    parts = ['<?xml version="1.0"?>', '<robot name="xmate_er7_pro_lapcam">', _link("base_link", 5.0, 0.08, 0.0)]
    parent = "base_link"
    axes = {"z": "0 0 1", "y": "0 1 0"}
    for i, name in enumerate(JOINT_NAMES):
        child = f"link{i + 1}"
        seg = _JOINT_Z[i + 1] if i + 1 < len(_JOINT_Z) else 0.0
        parts.append(_link(child, _LINK_MASS[i + 1], 0.055 - 0.004 * i, seg))
        lim = _JOINT_LIMIT[i]
        parts.append(
            f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {_JOINT_Z[i]:.5f}" rpy="0 0 0"/><axis xyz="{axes[_JOINT_AXIS[i]]}"/>'
            f'<limit lower="{-lim}" upper="{lim}" effort="100" velocity="{_JOINT_VEL[i]}"/></joint>')
        parent = child
    # link7's frame is at joint 7; the flange closes the last published segment.
    parts.append(_link("flange", 0.1, 0.03, 0.0))
    parts.append(f'<joint name="flange_joint" type="fixed"><parent link="link7"/><child link="flange"/>'
                 f'<origin xyz="0 0 {_JOINT_Z[-1]:.5f}"/></joint>')
    # Adapter, shaft, tip and optics.
    parts.append(_link("scope_base", 0.3, scope.shaft_radius, scope.shaft_length, "0.2 0.2 0.22 1"))
    parts.append(f'<joint name="scope_mount" type="fixed"><parent link="flange"/><child link="scope_base"/>'
                 f'<origin xyz="0 0 {scope.adapter_length:.5f}"/></joint>')
    parts.append(_link("scope_tip", 0.01, scope.shaft_radius, 0.0))
    parts.append(f'<joint name="scope_shaft" type="fixed"><parent link="scope_base"/><child link="scope_tip"/>'
                 f'<origin xyz="0 0 {scope.shaft_length:.5f}"/></joint>')
    parts.append(_link("camera_optical", 0.001, 0.004, 0.0))
    tilt = math.radians(scope.view_angle_deg)
    parts.append(f'<joint name="camera_optics" type="fixed"><parent link="scope_tip"/><child link="camera_optical"/>'
                 f'<origin xyz="0 0 0" rpy="{tilt:.9f} 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def joint_limits() -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(lower, upper, max velocity) per joint, as written in the URDF."""
    return tuple(-x for x in _JOINT_LIMIT), _JOINT_LIMIT, _JOINT_VEL


def write_urdf(path: str | Path, scope: ScopeGeometry = ScopeGeometry()) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = urdf_string(scope)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


URDF_DIR = Path(__file__).with_name("urdf")


@dataclass(frozen=True)
class RobotConfig:
    """The arm, its scope and the trocar (config/robot.yaml): what the simulator, the controller
    and the supervisor share, so swapping the sim for the real arm is a change of parameters."""

    urdf_path: str = "lapcam_nodes/description/urdf/er7pro_scope.urdf"   # relative to the checkout, or absolute
    joint_names: tuple[str, ...] = JOINT_NAMES
    scope_base_frame: str = "scope_base"       # p_i, proximal end of the shaft
    scope_tip_frame: str = "scope_tip"         # p_{i+1}, distal end
    camera_frame: str = "camera_optical"       # z out of the lens, x right, y down
    scope_length: float = SCOPE_LENGTH         # m
    trocar_xyz: tuple[float, float, float] = (0.65, 0.0, 0.15)     # m, robot base frame
    lambda_initial: float = 0.55               # penetration ratio at the home pose
    #: home pose: the scope through the trocar at lambda_initial, 22 degrees from vertical
    initial_joint_positions: tuple[float, ...] = (0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0)

    def __post_init__(self):
        if len(self.initial_joint_positions) != len(self.joint_names):
            raise ValueError(f"{len(self.initial_joint_positions)} initial joint positions for "
                             f"{len(self.joint_names)} joints")
        if not (0.0 < self.lambda_initial < 1.0 and self.scope_length > 0):
            raise ValueError("lambda_initial must be in (0, 1) and scope_length positive")
#: The shipped arm + 0-degree scope (and its 30-degree sibling), written by write_urdf.
DEFAULT_URDF = URDF_DIR / "er7pro_scope.urdf"
URDF_30DEG = URDF_DIR / "er7pro_scope_30deg.urdf"

if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DEFAULT_URDF))
    ap.add_argument("--view-angle", type=float, default=0.0)
    ap.add_argument("--shaft-length", type=float, default=0.38)
    a = ap.parse_args()
    print(write_urdf(a.out, ScopeGeometry(shaft_length=a.shaft_length, view_angle_deg=a.view_angle)))
