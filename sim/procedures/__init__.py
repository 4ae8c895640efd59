"""Seeded simulated procedures with an expert camera operator: bags + truth sidecars.

Why: no expert recordings exist here, so the event parser, the strategy miner and the
direction predictor are developed on simulated procedures whose truth is known. A
procedure is a few minutes of surgery scripted from a seed (tasks: suturing,
dissection, instrument sweeps, two-instrument work, working-distance changes,
instrument exchange out of and back into the view, local and global changes of the
work site, bleeding that splatters the lens), image-space effects (sim/effects.py:
smoke, lens contamination, tissue deformation under the instrument), and the
privileged expert of sim/expert.py driving ControllerCore in predictor mode.

Output per procedure (``run_procedure``): a rosbag2 MCAP folder with only what a real
recording has (/camera/image_raw rgb8, /camera/camera_info, /joint_states at the
control rate; stamps = sim time from 0), and ``<bag>/truth.json`` (format in
docs/procedures.md) that mining never reads. The bag is byte-identical for a seed; the
sidecar too, apart from ``summary.wall_s`` (the run's wall time).

Modules: ``toolpath`` (instrument paths, contact), ``script`` (tasks and effects drawn
from the seed), ``config`` (ProcedureConfig), ``runner`` (the simulation loop and the
bag), ``frames`` (rendering plus image-space effects), ``labels`` (depth events, expert
responses), ``sidecar`` (truth.json). The CLI is scripts/generate_procedures.py.
"""
from __future__ import annotations

from typing import Any

from sim.procedures.config import ProcedureConfig
from sim.procedures.frames import apply_deformation, compose_frame, scope_out_fade
from sim.procedures.labels import RESPONSE_MIN_SHARE, depth_events, event_responses
from sim.procedures.script import TASKS, ProcedureScript, ScriptGeometry, Task, build_script
from sim.procedures.toolpath import JAW_CLOSED, JAW_OPEN, PRESS_HOVER, Interaction, PathBuilder, PathSeg, ToolPath

_RUNNER = ("ProcedureResult", "run_procedure")

__all__ = [
    "ProcedureConfig", "ProcedureResult", "run_procedure",
    "TASKS", "Task", "ProcedureScript", "ScriptGeometry", "build_script",
    "Interaction", "PathSeg", "PathBuilder", "ToolPath", "PRESS_HOVER", "JAW_OPEN", "JAW_CLOSED",
    "apply_deformation", "compose_frame", "scope_out_fade",
    "RESPONSE_MIN_SHARE", "depth_events", "event_responses",
]


def __getattr__(name: str) -> Any:
    # The runner pulls in pybullet, rclpy and the controller; tools that only relabel
    # sidecars (event_responses) should not pay for that, so it loads on first use.
    if name in _RUNNER:
        from sim.procedures import runner

        return getattr(runner, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
