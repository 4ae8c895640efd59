"""rosbag2-compatible MCAP bag writer (no rclpy).

Why: the wheels have no rosbag2, but our bags must open in ``ros2 bag``, Foxglove,
rosbags and mcap-ros2-support. We write the exact rosbag2 (Jazzy, metadata version 9)
layout with the ``mcap`` library, and make it survive a hard kill: every chunk goes
straight to the OS when it fills (``chunk_size``) or when it has been open for
``flush_interval_s``, so a SIGKILL loses at most the open chunk plus the summary, and
``lapcam_nodes.bag.recover`` rebuilds a valid bag from the rest.
"""

from __future__ import annotations

import io
import logging
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import mcap.writer as _mcap_writer_module
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel as _Channel
from mcap.records import Schema as _Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as _McapWriter

from . import schema as _schema
from .schema import BagError, BagExistsError

log = logging.getLogger(__name__)

__all__ = [
    "BagWriter",
    "METADATA_VERSION",
    "DEFAULT_CHUNK_SIZE",
    "qos_profile",
    "qos_from_rclpy",
    "normalize_qos",
    "qos_to_yaml",
    "LIBRARY",
]

METADATA_VERSION = 9  # rosbag2 Jazzy
DEFAULT_CHUNK_SIZE = 1024 * 1024
LIBRARY = f"lapcam-bag/0.2 ({LIBRARY_IDENTIFIER})"
PROVISIONAL_KEY = "lapcam.provisional"
# rclpy's serialize_message over-reports by 0 or 8 bytes (seen: JointState 8, String 0);
# anything longer than this is left alone rather than risk cutting real data.
MAX_TRIM = 16

# rmw enum values <-> rmw_qos_*_to_str names (rosbag2 metadata v9 writes the names).
_QOS_ENUMS: dict[str, list[str]] = {
    "history": ["system_default", "keep_last", "keep_all", "unknown"],
    "reliability": ["system_default", "reliable", "best_effort", "unknown", "best_available"],
    "durability": ["system_default", "transient_local", "volatile", "unknown", "best_available"],
    "liveliness": ["system_default", "automatic", "manual_by_node", "manual_by_topic",
                   "unknown", "best_available"],
}
INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE = {9223372036, 854775807}


def _duration(ns: int | None) -> dict[str, int]:
    ns = INFINITE_NS if ns is None else int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy(kind: str, value: Any) -> str:
    names = _QOS_ENUMS[kind]
    if hasattr(value, "value") and not isinstance(value, (int, str)):  # enum (rclpy)
        value = value.value
    if isinstance(value, bool):
        raise BagError(f"bad QoS {kind}: {value!r}")
    if isinstance(value, int):
        return names[value] if 0 <= value < len(names) else "unknown"
    text = str(value).strip().lower()
    for prefix in (f"rmw_qos_policy_{kind}_", f"{kind}_"):
        if text.startswith(prefix):
            text = text[len(prefix):]
    if text not in names:
        raise BagError(f"bad QoS {kind}: {value!r} (one of {', '.join(names)})")
    return text


def qos_profile(
    reliability: Any = "reliable",
    durability: Any = "volatile",
    history: Any = "unknown",
    depth: int = 0,
    deadline_ns: int | None = None,
    lifespan_ns: int | None = None,
    liveliness: Any = "automatic",
    liveliness_lease_duration_ns: int | None = None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 v9 stores it (None duration = infinite).

    The defaults are what rosbag2 records for a default rclpy publisher (the graph
    reports history unknown/depth 0 and infinite durations).
    """
    return {
        "history": _policy("history", history),
        "depth": int(depth),
        "reliability": _policy("reliability", reliability),
        "durability": _policy("durability", durability),
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns),
        "liveliness": _policy("liveliness", liveliness),
        "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def _ns_of(d: Any) -> int | None:
    """rclpy Duration / rmw-style {sec, nsec} / int ns -> int ns (0 stays 0)."""
    if d is None:
        return None
    if hasattr(d, "nanoseconds"):
        return int(d.nanoseconds)
    if isinstance(d, Mapping):
        return int(d.get("sec", 0)) * 1_000_000_000 + int(d.get("nsec", 0))
    return int(d)


def qos_from_rclpy(profile: Any) -> dict[str, Any]:
    """rclpy QoSProfile (duck-typed; e.g. TopicEndpointInfo.qos_profile) -> profile dict."""
    return qos_profile(
        reliability=profile.reliability,
        durability=profile.durability,
        history=profile.history,
        depth=int(getattr(profile, "depth", 0) or 0),
        deadline_ns=_ns_of(getattr(profile, "deadline", None)),
        lifespan_ns=_ns_of(getattr(profile, "lifespan", None)),
        liveliness=profile.liveliness,
        liveliness_lease_duration_ns=_ns_of(getattr(profile, "liveliness_lease_duration", None)),
        avoid_ros_namespace_conventions=bool(
            getattr(profile, "avoid_ros_namespace_conventions", False)),
    )


def _from_mapping(d: Mapping[str, Any]) -> dict[str, Any]:
    try:
        return qos_profile(
            reliability=d.get("reliability", "reliable"),
            durability=d.get("durability", "volatile"),
            history=d.get("history", "unknown"),
            depth=int(d.get("depth", 0)),
            deadline_ns=_ns_of(d.get("deadline")),
            lifespan_ns=_ns_of(d.get("lifespan")),
            liveliness=d.get("liveliness", "automatic"),
            liveliness_lease_duration_ns=_ns_of(d.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)),
        )
    except (TypeError, ValueError) as exc:
        raise BagError(f"bad QoS profile {dict(d)!r}: {exc}") from None


def normalize_qos(qos: Any) -> list[dict[str, Any]]:
    """Accept None, a YAML string (v8 ints or v9 names), a dict, a list, or rclpy profiles."""
    if qos is None:
        return [qos_profile()]
    if isinstance(qos, str):
        if not qos.strip():
            return []
        try:
            qos = _schema.load_yaml(qos)
        except (yaml.YAMLError, RecursionError) as exc:
            raise BagError(f"offered_qos_profiles is not YAML: {exc}".splitlines()[0]) from None
        if qos is None:
            return []
    if isinstance(qos, Mapping):
        return [_from_mapping(qos)]
    if hasattr(qos, "reliability") and hasattr(qos, "durability"):
        return [qos_from_rclpy(qos)]
    if isinstance(qos, Iterable):
        out = []
        for item in qos:
            if isinstance(item, Mapping):
                out.append(_from_mapping(item))
            elif hasattr(item, "reliability"):
                out.append(qos_from_rclpy(item))
            else:
                raise BagError(f"bad QoS profile: {item!r}")
        return out
    raise BagError(f"bad QoS: {qos!r}")


def qos_to_yaml(profiles: list[dict[str, Any]]) -> str:
    """The channel-metadata string rosbag2 writes (YAML block sequence; '' when empty)."""
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).rstrip("\n")


class _ZstdAtLevel:
    """Stands in for the ``zstandard`` module inside ``mcap.writer``.

    Why: mcap's writer compresses each chunk with ``zstandard.compress(data)``, always at
    zstd's default level 3, and has no setting for it; on camera images level 1 costs a
    third of the CPU for slightly larger chunks (docs/bags.md). The level is that of the
    BagWriter whose call is running on this thread (set around its mcap calls), so
    writers with different levels never mix; without one, zstandard's default applies."""

    def __init__(self) -> None:
        self.local = threading.local()

    def compress(self, data: bytes) -> bytes:
        level = getattr(self.local, "level", None)
        if level is None:
            return zstandard.compress(data)
        cache = self.local.__dict__.setdefault("compressors", {})  # not shareable across threads
        comp = cache.get(level)
        if comp is None:
            comp = cache[level] = zstandard.ZstdCompressor(level=level)
        return comp.compress(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(zstandard, name)


if not isinstance(_mcap_writer_module.zstandard, _ZstdAtLevel):
    _mcap_writer_module.zstandard = _ZstdAtLevel()
_ZSTD: _ZstdAtLevel = _mcap_writer_module.zstandard


class _DirectStream:
    """Unbuffered pass-through file so every record the mcap writer emits reaches the OS
    at once (a killed process then loses nothing already handed to write())."""

    def __init__(self, path: Path, fsync: bool) -> None:
        self._f = io.FileIO(str(path), "xb")
        self._pos = 0
        self._fsync = fsync

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            if n is None:  # pragma: no cover - non-blocking fds only
                continue
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


@dataclass
class _Topic:
    name: str
    type: str
    qos: list[dict[str, Any]]
    type_hash: str
    channel_id: int
    serialization_format: str = "cdr"
    count: int = 0
    sequence: int = 0
    sizer: Any = None  # exact-CDR-length function (trims rclpy's stray tail bytes)
    warned: bool = False


_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE, "": CompressionType.NONE}


class BagWriter:
    """Write a rosbag2 bag folder: ``<dir>/<dirname>_0.mcap`` + ``metadata.yaml``.

    Usage::

        with BagWriter("run1") as bag:
            bag.add_topic("/camera/image", "sensor_msgs/msg/Image", qos)
            bag.write("/camera/image", serialize_message(msg), t_ns)

    ``compression`` is MCAP chunk compression (zstd/lz4/none); rosbag2's own
    file/message compression fields stay empty, as rosbag2 does for storage-level
    compression. Thread-safe (one lock around each call).

    ``trim_cdr`` (default True): CDR payloads longer than their schema says are cut to
    the exact length. rclpy.serialization.serialize_message in these wheels returns a
    few stray tail bytes for types with strings/sequences, which rosbags rejects; raw
    DDS payloads are already exact and pass unchanged. Only a surplus of at most
    MAX_TRIM bytes is cut; a longer one is kept and logged.

    ``compression_level``: the zstd level of the chunks (None: zstd's default, 3).
    """

    def __init__(
        self,
        path_dir: str | os.PathLike[str],
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float | None = 1.0,
        fsync: bool = False,
        ros_distro: str = "jazzy",
        custom_data: Mapping[str, str] | None = None,
        trim_cdr: bool = True,
        compression_level: int | None = None,
    ) -> None:
        if compression not in _COMPRESSION:
            raise BagError(f"unknown compression {compression!r} (zstd, lz4 or none)")
        if compression_level is not None and not (-(1 << 17) <= int(compression_level)
                                                  <= zstandard.MAX_COMPRESSION_LEVEL):
            raise BagError(f"zstd compression level {compression_level} out of range "
                           f"(-131072..{zstandard.MAX_COMPRESSION_LEVEL})")
        self._level = None if compression_level is None else int(compression_level)
        self.path = Path(path_dir)
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(f"{self.path} exists already, not overwriting")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.path.mkdir()
        except FileExistsError:
            raise BagExistsError(f"{self.path} exists already, not overwriting") from None
        self.file_name = f"{self.path.name}_0.mcap"
        self.mcap_path = self.path / self.file_name
        self.metadata_path = self.path / "metadata.yaml"
        self.ros_distro = ros_distro
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._flush_interval = flush_interval_s
        self._trim_cdr = trim_cdr
        self._sizers: dict[str, Any] = {}
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._count = 0
        self._t_min: int | None = None
        self._t_max: int | None = None
        self._chunk_started: float | None = None
        self._closed = False
        self._stream = _DirectStream(self.mcap_path, fsync)
        self._mcap = _McapWriter(self._stream, chunk_size=int(chunk_size),
                                 compression=_COMPRESSION[compression])
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._write_metadata_yaml(provisional=True)

    # ---------------------------------------------------------------- topics
    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_yaml: Any = None,
        *,
        schema_text: str | None = None,
        type_hash: str | None = None,
        serialization_format: str = "cdr",
    ) -> int:
        """Register a topic (idempotent for the same type); returns the MCAP channel id.

        ``qos_yaml``: offered QoS profiles as rosbag2 writes them (YAML string, v8 ints
        or v9 names), a dict/list of dicts, rclpy QoSProfile(s), or None (default
        reliable/volatile). ``schema_text``/``type_hash`` default to the installed
        definition (SchemaNotFoundError if the type is not installed).
        """
        with self._lock:
            self._check_open()
            full_type = _schema.normalize_type_name(type_name)
            if name in self._topics:
                old = self._topics[name]
                if old.type != full_type:
                    raise BagError(f"topic {name} already added with type {old.type}, "
                                   f"not {full_type}")
                return old.channel_id
            profiles = normalize_qos(qos_yaml)
            if type_hash is None:
                type_hash = _schema.installed_type_hash(full_type)
            # Schema and channel go into the open chunk (mcap's writer) AND straight into
            # the data section now, so a bag killed before its first chunk completes
            # still names its topics (duplicate records with equal ids are valid MCAP).
            rb = RecordBuilder()
            schema_id = self._schemas.get(full_type)
            if schema_id is None:
                text = _schema.schema_text(full_type) if schema_text is None else schema_text
                data = text.encode("utf-8")
                schema_id = self._mcap.register_schema(
                    name=full_type, encoding="ros2msg", data=data)
                _Schema(id=schema_id, name=full_type, encoding="ros2msg", data=data).write(rb)
                self._schemas[full_type] = schema_id
                self._sizers[full_type] = (_schema.cdr_sizer(full_type, text)
                                           if self._trim_cdr and text.strip() else None)
            metadata = {"offered_qos_profiles": qos_to_yaml(profiles),
                        "topic_type_hash": type_hash or ""}
            channel_id = self._mcap.register_channel(
                topic=name, message_encoding=serialization_format, schema_id=schema_id,
                metadata=metadata)
            _Channel(id=channel_id, topic=name, message_encoding=serialization_format,
                     schema_id=schema_id, metadata=metadata).write(rb)
            self._stream.write(rb.end())
            self._topics[name] = _Topic(
                name, full_type, profiles, type_hash or "", channel_id, serialization_format,
                sizer=self._sizers.get(full_type) if serialization_format == "cdr" else None)
            self._write_metadata_yaml(provisional=True)
            return channel_id

    @property
    def topics(self) -> dict[str, str]:
        return {t.name: t.type for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return self._count

    # ---------------------------------------------------------------- messages
    def write(
        self,
        topic: str,
        serialized_bytes: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Append one CDR message (log_time = receive time, ns since epoch)."""
        with self._lock:
            self._check_open()
            t = self._topics.get(topic)
            if t is None:
                raise BagError(f"topic {topic} was not added (call add_topic first)")
            log_time_ns = int(log_time_ns)
            if log_time_ns < 0:
                raise BagError(f"negative log time {log_time_ns} on {topic}")
            data = bytes(serialized_bytes)
            if t.sizer is not None:
                try:
                    extra = len(data) - t.sizer(data)
                    if 0 < extra <= MAX_TRIM:
                        data = data[:len(data) - extra]
                    elif extra > MAX_TRIM and not t.warned:
                        t.warned = True
                        log.warning("%s: message is %d bytes longer than the %s schema says; "
                                    "written unchanged (schema mismatch?)", topic, extra, t.type)
                except ValueError as exc:
                    if not t.warned:
                        t.warned = True
                        log.warning("%s: message does not match the %s schema (%s); "
                                    "written unchanged", topic, t.type, exc)
            t.sequence += 1
            _ZSTD.local.level = self._level
            try:
                self._mcap.add_message(
                    channel_id=t.channel_id,
                    log_time=log_time_ns,
                    data=data,
                    publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                    sequence=(t.sequence if sequence is None else int(sequence)) & 0xFFFFFFFF,
                )
                now = time.monotonic()
                if self._chunk_started is None:
                    self._chunk_started = now  # first message of the open chunk
                if (self._flush_interval is not None
                        and now - self._chunk_started >= self._flush_interval):
                    self._mcap.flush()
                    self._chunk_started = None
            finally:
                _ZSTD.local.level = None
            t.count += 1
            self._count += 1
            self._t_min = log_time_ns if self._t_min is None else min(self._t_min, log_time_ns)
            self._t_max = log_time_ns if self._t_max is None else max(self._t_max, log_time_ns)

    def flush(self) -> None:
        """Close the open chunk now (e.g. from a recorder timer when traffic is sparse)."""
        with self._lock:
            if not self._closed:
                _ZSTD.local.level = self._level
                try:
                    self._mcap.flush()
                finally:
                    _ZSTD.local.level = None
                self._chunk_started = None

    # ---------------------------------------------------------------- closing
    def close(self) -> None:
        """Finish the MCAP (summary, footer, 'rosbag2' metadata) and final metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            _ZSTD.local.level = self._level
            try:
                self._mcap.flush()
                meta = self._metadata(provisional=False)
                self._mcap.add_metadata(
                    "rosbag2",
                    {"serialized_metadata": yaml.safe_dump(
                        meta, default_flow_style=False, sort_keys=False)})
                self._mcap.finish()
            finally:
                _ZSTD.local.level = None
                self._stream.close()
            self._write_metadata_yaml(provisional=False)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {self.path} is closed")

    # ---------------------------------------------------------------- metadata
    def _metadata(self, provisional: bool) -> dict[str, Any]:
        start = self._t_min or 0
        duration = (self._t_max - self._t_min) if self._t_min is not None else 0
        count = 0 if provisional else self._count
        custom = dict(self.custom_data)
        if provisional:
            custom[PROVISIONAL_KEY] = "true"
        return build_metadata(
            file_name=self.file_name,
            topics=[
                {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                 "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash,
                 "message_count": 0 if provisional else t.count}
                for t in self._topics.values()
            ],
            start_ns=0 if provisional else start,
            duration_ns=0 if provisional else duration,
            message_count=count,
            custom_data=custom or None,
            ros_distro=self.ros_distro,
        )

    def _write_metadata_yaml(self, provisional: bool) -> None:
        write_metadata_yaml(self.metadata_path, self._metadata(provisional))


def build_metadata(
    *,
    file_name: str,
    topics: list[dict[str, Any]],
    start_ns: int,
    duration_ns: int,
    message_count: int,
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = "jazzy",
) -> dict[str, Any]:
    """rosbag2 BagMetadata (version 9) as a plain dict (the value of the top-level key)."""
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration_ns)},
        "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
        "message_count": int(message_count),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t["name"],
                    "type": t["type"],
                    "serialization_format": t.get("serialization_format", "cdr"),
                    "offered_qos_profiles": t["offered_qos_profiles"],
                    "type_description_hash": t.get("type_description_hash", ""),
                },
                "message_count": int(t.get("message_count", 0)),
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{
            "path": file_name,
            "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
            "duration": {"nanoseconds": int(duration_ns)},
            "message_count": int(message_count),
        }],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ros_distro,
    }


def write_metadata_yaml(path: Path, info: dict[str, Any]) -> None:
    """Atomically (tmp + rename) write metadata.yaml with the rosbag2 top-level key."""
    text = yaml.safe_dump({"rosbag2_bagfile_information": info},
                          default_flow_style=False, sort_keys=False)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
