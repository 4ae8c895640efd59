"""Message classes by type name ("pkg/msg/Type"), without rosidl_runtime_py (not in the wheels):
the one lookup, used by the nodes, the bag reader and the benchmarks."""
from __future__ import annotations

import importlib
from functools import lru_cache


@lru_cache(maxsize=None)
def get_message(type_name: str):
    """The installed Python class of a ROS interface type; LookupError if it is not installed."""
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(p.isidentifier() for p in parts):
        raise LookupError(f"not a ROS type name: {type_name!r} (want pkg/msg/Type)")
    pkg, kind, name = parts
    try:
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError):
        raise LookupError(f"type {type_name} is not installed in this environment") from None
    if not any(hasattr(c, a) for c in (cls, type(cls)) for a in ("_TYPE_SUPPORT", "__import_type_support__")):
        raise LookupError(f"{type_name} is not a ROS message class")
    return cls
