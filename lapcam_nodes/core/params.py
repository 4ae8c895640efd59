"""Read ROS 2 parameter files (``/**: ros__parameters: {...}``) without rclpy.

Nested keys flatten to dotted names, as rclpy does (``limits: {v_tip_max: ..}`` ->
``limits.v_tip_max``), so offline tools and tests see exactly what the nodes see.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Mapping

import yaml

REPO_ROOT = Path(__file__).resolve().parents[2]
#: the shipped parameter files (config/*.yaml)
CONFIG_DIR = REPO_ROOT / "config"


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


def config(cls: type, *names: str, prefix: str = ""):
    """Settings as the shipped config/ files give them (what a node started by the scripts runs
    with), for offline tools and benchmarks: ``config(RobotConfig, "robot.yaml")``."""
    return from_flat(cls, ros_params(*(CONFIG_DIR / n for n in names)), prefix, strict=False)


def ros_params(*paths: str | Path) -> dict[str, Any]:
    """Merge the ``/**`` parameters of the given files, later files winning."""
    out: dict[str, Any] = {}
    for path in paths:
        doc = yaml.safe_load(Path(path).read_text()) or {}
        for node, body in doc.items():
            if node in ("/**", "**") and isinstance(body, dict):
                out.update(_flatten(body.get("ros__parameters", {}) or {}))
    return out


# ---------------------------------------------------------------- dataclass <-> flat parameters
# Each core's settings dataclass holds its one default. ROS parameters are declared from it
# (common.declare_params), parameter files are read into it (from_flat), and tests compare
# config/ with it (flat_defaults), so no second default can drift from the first.

def _ros_value(value: Any) -> Any:
    """A default as ROS parameters carry it: tuples become lists, nested tuples flatten."""
    if isinstance(value, tuple) or isinstance(value, list):
        out: list = []
        for x in value:
            out.extend(_ros_value(x) if isinstance(x, (tuple, list)) else [x])
        return out
    return value


def flat_defaults(cls: type, prefix: str = "") -> dict[str, Any]:
    """``{dotted name: default}`` for every field of a settings dataclass, nested ones dotted.

    Fields with ``metadata={"ros": False}`` are not parameters (derived or runtime values)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.metadata.get("ros", True) is False:
            continue
        name = prefix + f.name
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            raise TypeError(f"{cls.__name__}.{f.name} has no default: every setting needs one")
        if dataclasses.is_dataclass(default):
            out.update(flat_defaults(type(default), name + "."))
        else:
            out[name] = _ros_value(default)
    return out


def coerce(name: str, value: Any, default: Any) -> Any:
    """``value`` in the type of ``default``; ValueError naming the parameter otherwise."""
    try:
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise TypeError
            return value
        if isinstance(default, float):
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if isinstance(default, int):
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError
            return int(value)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise TypeError
            return value
        if isinstance(default, (list, tuple)):
            if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                raise TypeError
            items = list(value)
            flat_default = _ros_value(default)
            if flat_default and isinstance(flat_default[0], float):
                items = [float(x) for x in items]
            elif flat_default and isinstance(flat_default[0], int) and not isinstance(flat_default[0], bool):
                items = [int(x) for x in items]
            if default and isinstance(default[0], (tuple, list)):      # tuple of tuples: regroup
                width = len(default[0])
                if len(items) % width:
                    raise ValueError(f"parameter '{name}': {len(items)} numbers, not a multiple of {width}")
                items = [tuple(items[i:i + width]) for i in range(0, len(items), width)]
            return type(default)(items) if isinstance(default, tuple) else items
        return value
    except (TypeError, ValueError) as e:
        if isinstance(e, ValueError) and str(e).startswith("parameter"):
            raise
        raise ValueError(f"parameter '{name}': {value!r} is not a {type(default).__name__}") from None


def from_flat(cls: type, flat: Mapping[str, Any], prefix: str = "", strict: bool = True):
    """A settings dataclass from flat (dotted) parameters; missing names keep their default.

    ``strict``: a name under ``prefix`` that is no field is an error (a typo in a parameter
    file must not silently leave the default in force)."""
    defaults = flat_defaults(cls, prefix)
    if strict:
        unknown = sorted(k for k in flat if k.startswith(prefix) and k not in defaults)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} parameter(s): {', '.join(unknown)}")
    return _build(cls, {k: v for k, v in flat.items() if k in defaults}, prefix)


def _build(cls: type, flat: Mapping[str, Any], prefix: str):
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.metadata.get("ros", True) is False:
            continue
        name = prefix + f.name
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default):
            kw[f.name] = _build(type(default), flat, name + ".")
        elif name in flat:
            kw[f.name] = coerce(name, flat[name], default)
    return cls(**kw)


def from_nested(cls: type, d: Mapping[str, Any] | None, where: str = ""):
    """A settings dataclass tree from a nested dict (a JSON config such as config/events.json):
    missing names keep their default, an unknown name is a ValueError (a typo must not pass
    silently), dict-valued settings merge into their default."""
    d = dict(d or {})
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} parameter(s): {', '.join(where + u for u in unknown)}")
    kw: dict[str, Any] = {}
    for name, value in d.items():
        f = known[name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default):
            kw[name] = from_nested(type(default), value, f"{where}{name}.")
        elif isinstance(default, dict):
            kw[name] = {**default, **dict(value)}
        else:
            kw[name] = coerce(where + name, value, default)
    return cls(**kw)
