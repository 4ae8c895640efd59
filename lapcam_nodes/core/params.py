"""Read ROS 2 parameter files (``/**: ros__parameters: {...}``) without rclpy.

Nested keys flatten to dotted names, as rclpy does (``limits: {v_tip_max: ..}`` ->
``limits.v_tip_max``), so offline tools and tests see exactly what the nodes see.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

REPO_ROOT = Path(__file__).resolve().parents[2]


def resolve_path(path: str | Path) -> Path:
    """Config paths are relative to the repository root unless absolute."""
    p = Path(os.path.expanduser(str(path)))
    return p if p.is_absolute() else REPO_ROOT / p


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def ros_params(*paths: str | Path) -> dict[str, Any]:
    """Merge the ``/**`` parameters of the given files, later files winning."""
    out: dict[str, Any] = {}
    for path in paths:
        doc = yaml.safe_load(Path(path).read_text()) or {}
        for node, body in doc.items():
            if node in ("/**", "**") and isinstance(body, dict):
                out.update(_flatten(body.get("ros__parameters", {}) or {}))
    return out
