"""pybullet world of the laparoscope holder: arm + scope, abdomen, tissue, instruments.

Why kinematic: the real ER7 Pro is driven by joint-velocity commands through its
controller, so the sim integrates commanded velocities (clamped to the URDF limits
like a velocity-controlled arm) instead of simulating dynamics. pybullet is used for
forward kinematics and TinyRenderer images only; everything runs in DIRECT mode on
its own client id, so several worlds can live in one process. No rclpy here.

Scene (world = robot base frame, metres):
* abdominal wall: a 20 mm slab centred on the trocar height with holes at the
  trocar and at the instrument port, each with a grey-blue cannula ring marker;
* tissue: a height field over a plane at ``tissue_z`` (default -0.085) made of
  overlapping organ-like lobes (relief up to ~14 mm), procedurally textured
  (sim/textures.py), covering 0.4 m x 0.4 m around the home view centre, framed by
  a plain background out to 0.6 m;
* instrument: a black shaft (5 mm radius) through its own fixed port, with a
  metallic grey clevis and two jaws (15 mm in all) at the distal end; it pivots about
  the port so that its tip follows the scenario (sim/scenario.py), or any tool path
  given with ``set_tool_path`` (sim/procedures: jaw opening, withdrawal out of the
  view, absence; the protocol is in instrument.py);
* optional second instrument (``WorldConfig.second_instrument`` or
  ``set_second_tool_path``) through a second port on the other side, same geometry.

Modules: ``config`` (WorldConfig from config/), ``arm`` (joint-velocity stepping),
``tissue``, ``meshes``, ``scene`` and ``instrument`` (the bodies), ``render`` (images),
``truth`` (ground truth), ``simworld`` (SimWorld, which holds them together), ``cli``
(``python -m sim.world --bench`` for render/step timings, ``--snapshot out.png [--time T]``
for a picture of the view at time T with the arm at home).
"""
from __future__ import annotations

from sim.world.cli import bench, main
from sim.world.config import DEFAULT_CAMERA_YAML, DEFAULT_ROBOT_YAML, REPO_ROOT, WorldConfig
from sim.world.instrument import JAW_RGBA, SHAFT_RGBA
from sim.world.rotations import matrix_from_quat, quat_from_matrix
from sim.world.scene import BACKGROUND_RGB, CANNULA_RGBA, WALL_RGB
from sim.world.simworld import SimWorld
from sim.world.tissue import TissueSurface
from sim.world.truth import Truth

__all__ = [
    "SimWorld", "WorldConfig", "Truth", "TissueSurface",
    "REPO_ROOT", "DEFAULT_ROBOT_YAML", "DEFAULT_CAMERA_YAML",
    "SHAFT_RGBA", "JAW_RGBA", "CANNULA_RGBA", "WALL_RGB", "BACKGROUND_RGB",
    "matrix_from_quat", "quat_from_matrix", "bench", "main",
]
