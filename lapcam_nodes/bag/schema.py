"""Message definitions (ros2msg schema text and RIHS01 type hash) from installed .msg files.

Why: rosbag2 embeds the full message definition of every topic type in its MCAP
schemas so that a bag can be decoded without the type installed (Foxglove, rosbags,
mcap-ros2-support all rely on it). We rebuild that text exactly the way rosbag2's
``LocalMessageDefinitionSource`` does, from the ``.msg`` files that the ROS wheels
(and our ``msgs/`` build) install under ``<prefix>/share/<pkg>/msg/``, without rclpy.

This module also holds the error classes shared by the bag modules (it is the one
module everything else imports).
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

__all__ = [
    "BagError",
    "BagNotFoundError",
    "BagExistsError",
    "BagEmptyError",
    "BagCorruptError",
    "BagTruncatedError",
    "SchemaNotFoundError",
    "SEPARATOR",
    "normalize_type_name",
    "short_type_name",
    "find_interface_file",
    "schema_text",
    "type_hash",
    "installed_type_hash",
    "load_yaml",
    "schema_typestore",
    "cdr_sizer",
]


# --------------------------------------------------------------------------- errors
class BagError(Exception):
    """Base class of every bag error; ``str(err)`` is a one-line message for users."""


class BagNotFoundError(BagError):
    """The bag path does not exist or holds no .mcap file."""


class BagExistsError(BagError):
    """Refusing to write a bag where something already exists (never overwrite)."""


class BagEmptyError(BagError):
    """The file is empty (0 bytes, or not even a complete MCAP header)."""


class BagCorruptError(BagError):
    """The file is not MCAP, or a record in it is damaged."""


class BagTruncatedError(BagCorruptError):
    """The file ends early (hard-killed recorder); messages before the cut are readable.

    ``recovered`` is the number of messages that were read before the cut.
    """

    def __init__(self, message: str, recovered: int = 0) -> None:
        super().__init__(message)
        self.recovered = recovered


class SchemaNotFoundError(BagError, LookupError):
    """No installed .msg definition for a type (or one of its dependencies)."""


def load_yaml(text: str):
    """``yaml.safe_load`` for text that comes from a bag (metadata.yaml, QoS strings).

    Why: PyYAML's pure-Python parser takes seconds, then raises RecursionError, on a few
    thousand nested brackets (a damaged or hostile file); libyaml (CSafeLoader, in the
    wheels) parses the same text in milliseconds and stops at a nesting depth of 1000
    with a YAMLError. Without libyaml, deep flow nesting is refused before parsing."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", None)
    if loader is None:
        depth = worst = 0
        for ch in text:
            if ch in "[{":
                depth += 1
                worst = max(worst, depth)
            elif ch in "]}":
                depth -= 1
        if worst > 200:
            raise yaml.YAMLError(f"nesting depth {worst} (over 200)")
        loader = yaml.SafeLoader
    return yaml.load(text, Loader=loader)


# --------------------------------------------------------------------------- names
SEPARATOR = "=" * 80
_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_FULL_RE = re.compile(rf"^({_NAME})/({_NAME})/({_NAME})$")
_SHORT_RE = re.compile(rf"^({_NAME})/({_NAME})$")

# Same regex and primitive set as rosbag2_cpp/local_message_definition_source.cpp, so the
# dependency set (and therefore the order of the appended definitions) is identical.
_MSG_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string",
})
_MAX_DEPTH = 50


def _parse(type_name: str) -> tuple[str, str, str]:
    m = _FULL_RE.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _SHORT_RE.match(type_name)
    if m:
        return m.group(1), "msg", m.group(2)
    raise SchemaNotFoundError(f"type name not understood: {type_name!r} (want pkg/msg/Type)")


def normalize_type_name(type_name: str) -> str:
    """'pkg/Type' or 'pkg/msg/Type' -> 'pkg/msg/Type' (the name rosbag2 stores)."""
    pkg, ns, name = _parse(type_name)
    return f"{pkg}/{ns}/{name}"


def short_type_name(type_name: str) -> str:
    """'pkg/msg/Type' -> 'pkg/Type' (the name used after 'MSG: ' in schema text)."""
    pkg, _, name = _parse(type_name)
    return f"{pkg}/{name}"


# --------------------------------------------------------------------------- lookup
def _prefixes() -> list[Path]:
    """Install prefixes to search, in ament order (AMENT_PREFIX_PATH first)."""
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            out.append(Path(p))
    for p in (os.environ.get("VIRTUAL_ENV"), sys.prefix):
        if p:
            out.append(Path(p))
    seen: set[Path] = set()
    uniq = []
    for p in out:
        if p not in seen:
            seen.add(p)
            uniq.append(p)
    return uniq


def _package_share(pkg: str) -> Path | None:
    """The package's share directory via the ament resource index (fallback: share/<pkg>)."""
    prefixes = _prefixes()
    for prefix in prefixes:
        if (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).exists():
            return prefix / "share" / pkg
    for prefix in prefixes:
        if (prefix / "share" / pkg).is_dir():
            return prefix / "share" / pkg
    return None


def find_interface_file(type_name: str, ext: str = ".msg") -> Path | None:
    """Path of the installed interface file (e.g. .msg, .json) for a type, or None."""
    pkg, ns, name = _parse(type_name)
    share = _package_share(pkg)
    if share is None:
        return None
    path = share / ns / f"{name}{ext}"
    return path if path.is_file() else None


@functools.lru_cache(maxsize=512)
def _msg_text(type_name: str) -> str:
    path = find_interface_file(type_name, ".msg")
    if path is None:
        raise SchemaNotFoundError(f"no installed .msg definition for {type_name}")
    return path.read_text(encoding="utf-8")


def _dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for m in _MSG_FIELD_TYPE_RE.finditer(text):
        typ = m.group(1)
        if typ in _PRIMITIVES:
            continue
        deps.add(typ if "/" in typ else f"{package}/{typ}")
    return sorted(deps)  # std::set order, as rosbag2


@functools.lru_cache(maxsize=512)
def schema_text(type_name: str) -> str:
    """The ros2msg schema rosbag2 writes for ``type_name``.

    The .msg text, then for each dependency (depth-first, each once, in sorted order per
    level) a newline, a line of 80 '=', a line 'MSG: pkg/Type' and its .msg text.
    Raises SchemaNotFoundError when the type or a dependency is not installed.
    """
    root = normalize_type_name(type_name)
    seen: set[str] = set()

    def rec(name: str, depth: int) -> str:
        if depth <= 0:
            raise SchemaNotFoundError(f"max recursion depth resolving definition of {root}")
        pkg = _parse(name)[0]
        text = _msg_text(normalize_type_name(name))
        out = text
        for dep in _dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            out += "\n" + SEPARATOR + "\n" + f"MSG: {dep}\n" + rec(dep, depth - 1)
        return out

    return rec(root, _MAX_DEPTH)


@functools.lru_cache(maxsize=512)
def installed_type_hash(type_name: str) -> str:
    """RIHS01 hash of an installed type from rosidl's share/<pkg>/msg/<Type>.json, or ''."""
    try:
        full = normalize_type_name(type_name)
        path = find_interface_file(full, ".json")
    except SchemaNotFoundError:
        return ""
    if path is None:
        return ""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        for entry in data.get("type_hashes", []):
            if entry.get("type_name") == full:
                return str(entry.get("hash_string", ""))
    except (OSError, ValueError, AttributeError):
        return ""
    return ""


type_hash = installed_type_hash


# --------------------------------------------------------------------------- CDR via rosbags
# Why rosbags: it parses ros2msg schema text (the concatenated rosbag2 form included) and
# generates CDR (de)serialisers for it; the embedded-schema decoder and the exact-size
# check below are its code, not ours (docs/bags.md: measured against the former own code).
def schema_typestore(schema_name: str, text: str):
    """A rosbags Typestore holding the types of one ros2msg schema (root and dependencies).

    Raises BagError when rosbags cannot parse the text."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.store import Typestore

    try:
        types = get_types_from_msg(text, normalize_type_name(schema_name))
        store = Typestore()
        store.register(types)
        store.get_msgdef(normalize_type_name(schema_name))  # resolves every nested type now
    except BagError:
        raise
    except Exception as exc:  # rosbags' TypesysError, and what its parser raises on garbage
        why = (str(exc).splitlines() or [""])[0][:200] or type(exc).__name__
        raise BagError(f"cannot parse the ros2msg schema of {schema_name} ({why})") from None
    return store


# Why a size check at all: rclpy.serialization.serialize_message (rmw_fastrtps in these
# wheels) returns the *estimated* buffer length, i.e. the exact CDR plus up to ~8 stray
# bytes for types with strings/sequences, and rosbags rejects such messages ("CDR message
# size mismatch"); raw DDS payloads are exact. The writer trims to the size found here.
@functools.lru_cache(maxsize=256)  # rosbags generates code per type: once per process
def cdr_sizer(schema_name: str, text: str):
    """Return ``f(data) -> exact CDR length`` (incl. the 4-byte encapsulation header) for a
    ros2msg schema, or None when rosbags cannot handle the schema. ``f`` raises ValueError
    when the data does not hold a complete message of that type."""
    import struct

    from rosbags.serde import SerdeError

    try:
        store = schema_typestore(schema_name, text)
    except BagError:
        return None
    msgdef = store.get_msgdef(normalize_type_name(schema_name))
    funcs = (msgdef.deserialize_cdr_be, msgdef.deserialize_cdr_le)

    def size(data) -> int:
        buf = memoryview(data)
        if len(buf) < 4:
            raise ValueError("shorter than the CDR header")
        if buf[0] != 0 or buf[1] not in (0, 1):
            raise ValueError("unsupported CDR encapsulation")
        try:
            _, pos = funcs[buf[1]](buf[4:], 0, msgdef.cls, store)
        except (SerdeError, struct.error, UnicodeDecodeError, ValueError, IndexError,
                OverflowError, MemoryError) as exc:
            raise ValueError(f"data does not match the schema ({exc})") from None
        if 4 + pos > len(buf):  # a string sliced past the end does not raise
            raise ValueError("data shorter than the schema requires")
        return 4 + pos

    return size
