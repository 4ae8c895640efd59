"""Rebuild a valid bag from a truncated/damaged one (hard-killed recorder).

Why: a SIGKILLed or power-cut recorder leaves an MCAP without summary and footer, a
half-written last chunk and a provisional metadata.yaml; rosbags/Foxglove refuse or
misread such files. We copy every message of every complete chunk (with its original
log/publish times, sequence, schema text, QoS and type hash) into a NEW bag folder
written by BagWriter. The input is opened read-only and never modified.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from .reader import BagReader, ChannelInfo
from .schema import BagError, BagExistsError
from .writer import DEFAULT_CHUNK_SIZE, PROVISIONAL_KEY, BagWriter

__all__ = ["recover", "RecoverReport"]


@dataclass
class RecoverReport:
    source: Path
    output: Path
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    was_complete: bool = False
    truncated: bool = False
    corrupt_chunks: int = 0
    problems: list[str] = field(default_factory=list)

    def summary(self) -> str:
        state = ("input was complete" if self.was_complete and not self.corrupt_chunks
                 else "input was truncated" if self.truncated else "input was damaged")
        extra = f", {self.corrupt_chunks} damaged chunk(s) skipped" if self.corrupt_chunks else ""
        return (f"recovered {self.messages} messages on {len(self.topics)} topics into "
                f"{self.output} ({state}{extra})")


def recover(
    broken: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    compression: str = "zstd",
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> RecoverReport:
    """Copy all readable messages of ``broken`` (bag folder or .mcap) into new bag ``out``.

    Raises BagExistsError if ``out`` exists, BagError subclasses if ``broken`` is not
    a readable MCAP at all (bad magic, empty file, missing). Messages of a topic whose
    schema record is lost (or whose type name or QoS is damaged) cannot be written to a
    valid bag: they are left out and named in ``problems``; the other topics are copied.
    """
    src, dst = Path(broken), Path(out)
    if dst.exists() or dst.is_symlink():
        raise BagExistsError(f"{dst} exists already, not overwriting")
    if src.exists():
        s, d = src.resolve(), dst.resolve()
        if d == s or s in d.parents:
            raise BagError(f"output {dst} must not be inside the input bag {src}")
    reader = BagReader(src)
    meta = reader.bag_metadata or {}
    custom = meta.get("custom_data")
    custom = {k: v for k, v in custom.items() if k != PROVISIONAL_KEY} if isinstance(custom, dict) else {}
    distro = str(meta.get("ros_distro") or reader.ros_distro or "jazzy")
    report = RecoverReport(src, dst, was_complete=reader.complete)
    added: set[str] = set()
    unusable: dict[str, int] = {}  # topics that cannot be rebuilt: messages counted, not copied
    why: dict[str, str] = {}

    def add(writer: BagWriter, ch: ChannelInfo) -> bool:
        if ch.topic in added:
            return True
        if ch.topic in why:
            return False
        if ch.schema is None:
            why[ch.topic] = f"has no schema in {src}"
            return False
        try:
            writer.add_topic(
                ch.topic, ch.schema.name, ch.metadata.get("offered_qos_profiles", ""),
                schema_text=ch.schema.data, type_hash=ch.type_hash,
                serialization_format=ch.message_encoding,
            )
        except BagError as exc:  # a damaged type name or QoS text
            why[ch.topic] = f"cannot be rebuilt ({exc})"
            return False
        added.add(ch.topic)
        report.topics.setdefault(ch.topic, 0)
        return True

    with BagWriter(dst, compression=compression, chunk_size=chunk_size,
                   flush_interval_s=None, ros_distro=distro, custom_data=custom) as writer:
        for m in reader.raw_messages(tolerate_truncation=True):
            if not add(writer, m.channel):
                unusable[m.topic] = unusable.get(m.topic, 0) + 1
                continue
            writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns, m.sequence)
            report.messages += 1
            report.topics[m.topic] += 1
        rep = reader.last_report
        # topics whose channel was read but that have no surviving message
        for f in reader._files:  # noqa: SLF001 - same package
            for ch in f.channels.values():
                if ch.schema is not None:
                    add(writer, ch)
    report.truncated = rep.truncated
    report.corrupt_chunks = rep.corrupt_chunks
    report.problems = list(rep.problems) + [
        f"topic {t} {why[t]}: its {n} messages were not copied" for t, n in sorted(unusable.items())]
    return report
