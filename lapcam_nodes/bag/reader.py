"""Reader for rosbag2 MCAP bags (folder or bare .mcap), tolerant of hard-killed recorders.

Why our own record scanner instead of ``mcap.reader``: the mcap library reads short
(truncated) records without noticing, so a half-written chunk can surface as garbage
or a confusing traceback. Here every record's length is checked against the file size
before it is read, every chunk is decompressed and CRC-checked as a whole before any of
its messages is yielded, and a cut file yields exactly the messages of its complete
chunks. ``messages()`` needs no ROS; ``decoded()`` uses rclpy for installed types and the
embedded schema (decoded by rosbags) for the rest.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import (
    Channel,
    ChunkIndex,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from lapcam_nodes.msgtypes import get_message

from .schema import (
    BagCorruptError,
    BagEmptyError,
    BagError,
    BagNotFoundError,
    BagTruncatedError,
    installed_type_hash,
    load_yaml,
    normalize_type_name,
    schema_typestore,
)

__all__ = [
    "BagReader",
    "RawMessage",
    "TopicInfo",
    "ReadReport",
    "to_plain",
]

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT, _OP_ATTACHMENT_INDEX = 7, 8, 9, 10
_OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX, _OP_SUMMARY_OFFSET, _OP_DATA_END = (
    11, 12, 13, 14, 15)
_FOOTER_LEN = 9 + 20
_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_MSG_HEAD = struct.Struct("<HIQQ")
_REC_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
# what parsing a damaged record body can raise (mcap's EndOfFile is an McapError)
_PARSE_ERRORS = (ValueError, struct.error, UnicodeDecodeError, KeyError, McapError)


# ----------------------------------------------------------------------------- data types
@dataclass(frozen=True)
class SchemaInfo:
    id: int
    name: str
    encoding: str
    data: str


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    schema: SchemaInfo | None

    @property
    def type(self) -> str:
        return self.schema.name if self.schema else ""

    @property
    def type_hash(self) -> str:
        return self.metadata.get("topic_type_hash", "")


class RawMessage(NamedTuple):
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    channel: ChannelInfo


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type: str
    count: int
    serialization_format: str
    offered_qos_profiles: str
    type_hash: str
    schema_encoding: str


@dataclass
class ReadReport:
    """What one pass over the bag saw (also kept as ``BagReader.last_report``)."""

    messages: int = 0
    truncated: bool = False
    corrupt_chunks: int = 0
    problems: list[str] = field(default_factory=list)
    summary_damaged: bool = False  # a summary was there but failed its checks (data intact)

    @property
    def ok(self) -> bool:
        return not self.truncated and not self.corrupt_chunks and not self.summary_damaged


class _Cut(Exception):
    """Internal: the file ends (or its framing breaks) at this point."""


def _read(cls: Any, body: Any, *args: Any) -> Any:
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))), *args)


def _decompress(compression: str, data: bytes, size: int) -> bytes | bytearray:
    """Decompress a chunk, never producing more than the ``size`` it claims.

    Why streamed: a damaged chunk may claim any uncompressed size (up to 2**64) and a
    damaged frame may expand far beyond it; output is built in 1 MiB pieces and the
    chunk is rejected as soon as it outgrows its own claim, so memory stays bounded by
    what the chunk really holds."""
    if compression == "":
        return data
    piece = 1 << 20
    out = bytearray()
    if compression == "zstd":
        import zstandard
        reader = zstandard.ZstdDecompressor().stream_reader(data)
        while True:
            got = reader.read(min(piece, size + 1 - len(out)) or 1)
            if not got:
                return out
            out += got
            if len(out) > size:
                raise ValueError(f"decompresses to more than the {size} bytes it claims")
    if compression == "lz4":
        import lz4.frame
        dec = lz4.frame.LZ4FrameDecompressor()
        buf = data
        while not dec.eof:
            got = dec.decompress(buf, max_length=piece)
            buf = b""
            out += got
            if len(out) > size:
                raise ValueError(f"decompresses to more than the {size} bytes it claims")
            if not got and dec.needs_input:
                raise ValueError("lz4 frame ends early")
        return out
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _parse_chunk(body: bytes) -> tuple[int, int, list[tuple[int, bytes]]]:
    """Chunk record body -> (start, end, inner records); ValueError if anything is off."""
    if len(body) < _CHUNK_HEAD.size + 4:
        raise ValueError("chunk header too short")
    start, end, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
    off = _CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", body, off)
    off += 4
    if off + clen + 8 > len(body):
        raise ValueError("chunk compression field runs past the record")
    compression = body[off:off + clen].decode("utf-8")
    off += clen
    (dlen,) = struct.unpack_from("<Q", body, off)
    off += 8
    if off + dlen > len(body):
        raise ValueError("chunk data runs past the record")
    try:
        data = _decompress(compression, body[off:off + dlen], usize)
    except ValueError:
        raise
    except Exception as exc:  # zstd/lz4 errors have library-specific types
        raise ValueError(f"decompression failed ({exc})") from None
    if len(data) != usize:
        raise ValueError(f"uncompressed size {len(data)} != {usize}")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("CRC mismatch")
    recs: list[tuple[int, Any]] = []
    view = memoryview(data)
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            raise ValueError("record header cut inside chunk")
        op, length = _REC_HEAD.unpack_from(data, pos)
        pos += 9
        if pos + length > n:
            raise ValueError("record runs past chunk end")
        if op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
            recs.append((op, view[pos:pos + length]))
        pos += length
    return start, end, recs


# ----------------------------------------------------------------------------- one file
class _McapFile:
    """One .mcap file: header/footer/summary checks at open, strict linear scans."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.size = path.stat().st_size
        except FileNotFoundError:
            raise BagNotFoundError(f"no such file: {path}") from None
        except OSError as exc:
            raise BagError(f"{path}: cannot read ({exc.strerror or exc})") from None
        if not path.is_file():
            raise BagError(f"{path}: not a regular file")
        if self.size == 0:
            raise BagEmptyError(f"{path}: empty file (0 bytes)")
        try:
            f = path.open("rb")
        except OSError as exc:
            raise BagError(f"{path}: cannot read ({exc.strerror or exc})") from None
        with f:
            head = f.read(8)
            if head != MAGIC[:len(head)]:
                raise BagCorruptError(f"{path}: not an MCAP file (bad magic)")
            if len(head) < 8:
                raise BagEmptyError(f"{path}: file ends inside the MCAP magic ({self.size} bytes)")
            self.header: tuple[str, str] | None = None
            header_len: int | None = None
            if self.size >= 17:
                op, header_len = _REC_HEAD.unpack(f.read(9))
                if op != _OP_HEADER:
                    raise BagCorruptError(f"{path}: first record is not an MCAP header")
                if 17 + header_len <= self.size:
                    try:
                        h = _read(Header, f.read(header_len))
                    except _PARSE_ERRORS:
                        raise BagCorruptError(f"{path}: damaged MCAP header record") from None
                    self.header = (h.profile, h.library)
            self.data_start = 17 + header_len if self.header else 8
            self.schemas: dict[int, SchemaInfo] = {}
            self.channels: dict[int, ChannelInfo] = {}
            self._raw_channels: dict[int, Channel] = {}
            self.metadata: dict[str, dict[str, str]] = {}
            self.statistics: Statistics | None = None
            self.chunk_index: dict[int, ChunkIndex] = {}
            self._verified: set[tuple[str, int]] = set()
            self.complete = False
            self.has_summary = False
            self.footer_offset: int | None = None
            self.summary_start: int | None = None  # as the footer says (even if damaged)
            self.summary_problem = ""  # why a present summary was not used
            self._read_footer(f)
        if self.header is None:
            if self.complete and header_len is not None:
                raise BagCorruptError(f"{path}: damaged MCAP header record (length {header_len} "
                                      f"runs past the end of the {self.size}-byte file)")
            raise BagEmptyError(f"{path}: file ends inside the MCAP header ({self.size} bytes)")
        self._scan_stats: tuple[dict[int, int], int | None, int | None, ReadReport] | None = None

    # -- summary
    def _read_footer(self, f: io.BufferedReader) -> None:
        """Footer, then the summary if its CRC holds. Why the CRC: a bit flip in the
        statistics or chunk index would otherwise silently skip chunks or stretch the
        timeline; a summary that fails any check is ignored (the data section is read
        by a linear scan instead, so nothing before the damage is lost)."""
        if self.size < 8 + _FOOTER_LEN + 8:
            return
        footer = self.size - 8 - _FOOTER_LEN
        f.seek(footer)
        tail = f.read(_FOOTER_LEN + 8)
        if tail[-8:] != MAGIC:
            return
        op, length = _REC_HEAD.unpack_from(tail, 0)
        if op != _OP_FOOTER or length != 20:
            return
        summary_start, _summary_offset_start, crc = struct.unpack_from("<QQI", tail, 9)
        self.complete = True
        self.footer_offset = footer
        if summary_start != 0 and not self.data_start <= summary_start <= footer:
            self.summary_problem = f"footer points outside the file ({summary_start}); summary ignored"
            return
        if crc:
            start = summary_start or footer
            f.seek(start)
            if zlib.crc32(f.read(footer + 25 - start)) != crc:
                self.summary_problem = "summary CRC mismatch; summary ignored"
                return
        if summary_start == 0:
            return
        f.seek(summary_start)
        blob = f.read(footer - summary_start)
        pos = 0
        try:
            while pos < len(blob):
                if pos + 9 > len(blob):
                    raise ValueError("summary record header runs past the footer")
                op, length = _REC_HEAD.unpack_from(blob, pos)
                pos += 9
                if pos + length > len(blob):
                    raise ValueError("summary record runs past the footer")
                body = blob[pos:pos + length]
                pos += length
                if op == _OP_SCHEMA:
                    self._add_schema(_read(Schema, body), verified=bool(crc))
                elif op == _OP_CHANNEL:
                    self._add_channel(_read(Channel, body), verified=bool(crc))
                elif op == _OP_STATISTICS:
                    self.statistics = _read(Statistics, body)
                elif op == _OP_CHUNK_INDEX:
                    ci = _read(ChunkIndex, body)
                    self.chunk_index[ci.chunk_start_offset] = ci
                elif op == _OP_METADATA_INDEX:
                    mi = _read(MetadataIndex, body)
                    self._read_metadata_at(f, mi.offset, mi.length)
        except _PARSE_ERRORS as exc:
            self.summary_problem = f"damaged summary section ({exc}); summary ignored"
            self.schemas.clear()
            self.channels.clear()
            self._raw_channels.clear()
            self.metadata.clear()
            self.statistics = None
            self.chunk_index.clear()
            self._verified.clear()
            return
        self.has_summary = True
        self.summary_start = summary_start

    def _read_metadata_at(self, f: io.BufferedReader, offset: int, length: int) -> None:
        if offset + length > self.size or length < 9:
            raise ValueError("metadata index points outside the file")
        f.seek(offset)
        rec = f.read(length)
        op, blen = _REC_HEAD.unpack_from(rec, 0)
        if op != _OP_METADATA:
            raise ValueError("metadata index does not point at a metadata record")
        md = _read(Metadata, rec[9:9 + blen])
        self.metadata[md.name] = dict(md.metadata)

    def _add_schema(self, s: Schema, verified: bool = False) -> None:
        """First record of an id wins, except that a CRC-checked copy (inside a chunk,
        or in a summary whose CRC held) replaces an unchecked one that differs: our
        writer also puts each schema/channel record bare into the data section, where a
        bit flip is not caught."""
        info = SchemaInfo(s.id, s.name, s.encoding, bytes(s.data).decode("utf-8", errors="replace"))
        old = self.schemas.get(s.id)
        if old is not None and (old == info or not verified or ("s", s.id) in self._verified):
            if verified:
                self._verified.add(("s", s.id))
            return
        self.schemas[s.id] = info
        if verified:
            self._verified.add(("s", s.id))
        # channels seen before their schema (not in valid files) get it now
        for cid, raw in list(self._raw_channels.items()):
            if raw.schema_id == s.id:
                self._add_channel(raw, force=True)

    def _add_channel(self, c: Channel, force: bool = False, verified: bool = False) -> None:
        old = self.channels.get(c.id)
        if old is not None and not force:
            same = (self._raw_channels[c.id] == c)
            if same or not verified or ("c", c.id) in self._verified:
                if verified and same:
                    self._verified.add(("c", c.id))
                return
        if verified:
            self._verified.add(("c", c.id))
        self._raw_channels[c.id] = c
        self.channels[c.id] = ChannelInfo(c.id, c.topic, c.message_encoding, dict(c.metadata),
                                          self.schemas.get(c.schema_id))

    # -- linear scan
    def scan(
        self,
        topics: set[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        strict: bool = False,
        report: ReadReport | None = None,
        want_data: bool = True,
    ) -> Iterator[RawMessage]:
        """Messages in file order. Truncation/corruption goes into ``report`` (tolerant)
        or raises after the last good message (``strict``).

        Where the framing breaks (a damaged record length, garbage between records), the
        scan resumes at the next intact chunk (found through the chunk index, or by
        searching for a chunk record whose fields and CRC hold), so one damaged record
        costs only itself; a cut file stops at its last complete chunk."""
        rep = report if report is not None else ReadReport()
        name = self.path.name
        if self.summary_problem:
            rep.summary_damaged = True
            rep.problems.append(f"{name}: {self.summary_problem} (read by a linear scan)")
        can_skip = self.has_summary  # all channels known up front: chunks may be skipped
        wanted_ids: set[int] | None = None
        if topics is not None and can_skip:
            wanted_ids = {cid for cid, ch in self.channels.items() if ch.topic in topics}
        # the data section ends where the summary (or the footer) starts
        data_end = self.size
        if self.complete:
            data_end = self.summary_start or self.footer_offset or self.size

        def want(ch: ChannelInfo, t: int) -> bool:
            if topics is not None and ch.topic not in topics:
                return False
            if start_ns is not None and t < start_ns:
                return False
            if end_ns is not None and t >= end_ns:
                return False
            return True

        def cut(msg: str) -> None:
            rep.truncated = True
            rep.problems.append(msg)
            if strict:
                raise BagTruncatedError(msg + f"; {rep.messages} messages read before it",
                                        recovered=rep.messages)

        def corrupt(msg: str) -> None:
            rep.corrupt_chunks += 1
            rep.problems.append(msg)
            if strict:  # msg starts with the file name: give the whole path
                raise BagCorruptError(f"{self.path.parent}/{msg}")

        with self.path.open("rb", buffering=1024 * 1024) as f:

            def lost_frame(pos: int, why: str, truncation: str | None) -> int | None:
                """Framing broke at ``pos``: the next chunk to resume at, or None (stop).
                ``truncation``: the message if this is a plain cut (unclosed file, and
                nothing intact follows)."""
                nxt = self._resync(f, pos, data_end)
                if nxt is not None:
                    corrupt(f"{name}: {why}; resumed at the next chunk (offset {nxt})")
                    return nxt
                if truncation is not None and not self.complete:
                    cut(truncation)
                else:
                    corrupt(f"{name}: {why}; nothing readable after it")
                return None

            pos = self.data_start
            while True:
                nxt: int | None = -1
                if pos >= data_end and self.complete:
                    if pos == data_end and data_end == self.footer_offset:
                        return  # a file without DataEnd record (allowed)
                    nxt = lost_frame(pos, f"data section runs into the summary/footer at {pos}", None)
                elif pos == self.size:
                    cut(f"{name}: file ends at {pos} bytes without footer "
                        "(recorder did not close the bag)")
                    return
                elif pos + 9 > self.size:
                    nxt = lost_frame(pos, f"record header cut at offset {pos}",
                                     f"{name}: file cut inside a record header at offset {pos}")
                if nxt is None:
                    return
                if nxt >= 0:
                    pos = nxt
                    continue
                f.seek(pos)
                op, length = _REC_HEAD.unpack(f.read(9))
                end = pos + 9 + length
                if end > self.size or (self.complete and end > data_end):
                    what = "chunk" if op == _OP_CHUNK else f"record (opcode {op})"
                    nxt = lost_frame(
                        pos, f"{what} at offset {pos} runs past the end of the data ({length} bytes)",
                        f"{name}: file cut inside a {what} at offset {pos} "
                        f"({self.size - pos - 9} of {length} bytes present)")
                    if nxt is None:
                        return
                    pos = nxt
                    continue
                if op == 0 or 16 <= op < 0x80:  # reserved opcodes: garbage, not a record
                    nxt = lost_frame(pos, f"invalid opcode {op} at offset {pos}", None)
                    if nxt is None:
                        return
                    pos = nxt
                    continue
                if op == _OP_CHUNK:
                    ci = self.chunk_index.get(pos) if can_skip else None
                    skip = False
                    if ci is not None:
                        if start_ns is not None and ci.message_end_time < start_ns:
                            skip = True
                        if end_ns is not None and ci.message_start_time >= end_ns:
                            skip = True
                        if (wanted_ids is not None and ci.message_index_offsets
                                and not (set(ci.message_index_offsets) & wanted_ids)):
                            skip = True
                    if not skip:
                        body = f.read(length)
                        try:
                            _, _, recs = _parse_chunk(body)
                            out = []
                            for rop, rbody in recs:
                                if rop == _OP_SCHEMA:
                                    self._add_schema(_read(Schema, rbody), verified=True)
                                elif rop == _OP_CHANNEL:
                                    self._add_channel(_read(Channel, rbody), verified=True)
                                else:
                                    out.append(self._message(rbody))
                        except _PARSE_ERRORS as exc:
                            corrupt(f"{name}: damaged chunk at offset {pos} ({exc}); skipped")
                            out = []
                        for m in out:
                            if want(m.channel, m.log_time_ns):
                                rep.messages += 1
                                yield m if want_data else m._replace(data=b"")
                elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_METADATA):
                    body = f.read(length)
                    try:
                        if op == _OP_SCHEMA:
                            self._add_schema(_read(Schema, body))
                        elif op == _OP_CHANNEL:
                            self._add_channel(_read(Channel, body))
                        elif op == _OP_METADATA:
                            md = _read(Metadata, body)
                            self.metadata[md.name] = dict(md.metadata)
                        else:
                            m = self._message(body)
                            if want(m.channel, m.log_time_ns):
                                rep.messages += 1
                                yield m
                    except _PARSE_ERRORS as exc:
                        corrupt(f"{name}: damaged record (opcode {op}) at offset "
                                f"{pos} ({exc}); skipped")
                elif op in (_OP_DATA_END, _OP_FOOTER):
                    expected = self.complete and end == data_end
                    if not expected:
                        nxt = self._resync(f, end, data_end)
                        if nxt is not None:  # garbage that looked like the end of the data
                            corrupt(f"{name}: stray end-of-data record at offset {pos}; "
                                    f"resumed at the next chunk (offset {nxt})")
                            pos = nxt
                            continue
                    if not self.complete:
                        cut(f"{name}: summary/footer missing (all data present)")
                    return
                elif op == _OP_HEADER:
                    corrupt(f"{name}: second header record at offset {pos}; skipped")
                # indexes, attachments, private opcodes: skipped
                pos = end

    def _resync(self, f: io.BufferedReader, after: int, limit: int) -> int | None:
        """Offset of the next plausible chunk record after ``after`` (before ``limit``).

        With a (CRC-checked) chunk index, its next entry; otherwise a search for opcode
        0x06 whose length, compression name and data length agree and fit the file (a
        chance match is ~2**-40; its CRC is still checked when it is read)."""
        if self.has_summary:
            for off in sorted(self.chunk_index):
                if off > after and self._chunk_at(f, off, limit):
                    return off
            return None
        block = 1 << 20
        start = after + 1
        while start < limit:
            f.seek(start)
            data = f.read(min(block + 64, limit - start))
            i = data.find(b"\x06")
            while 0 <= i < min(block, len(data)):
                if self._chunk_at(f, start + i, limit):
                    return start + i
                i = data.find(b"\x06", i + 1)
            start += block
        return None

    def _chunk_at(self, f: io.BufferedReader, off: int, limit: int) -> bool:
        f.seek(off)
        h = f.read(9 + 32)
        if len(h) < 41 or h[0] != _OP_CHUNK:
            return False
        (length,) = struct.unpack_from("<Q", h, 1)
        (clen,) = struct.unpack_from("<I", h, 9 + 28)
        if off + 9 + length > limit or length < 40 or clen > 4:
            return False
        rest = f.read(clen + 8)
        if len(rest) < clen + 8 or rest[:clen] not in (b"", b"zstd", b"lz4"):
            return False
        (dlen,) = struct.unpack_from("<Q", rest, clen)
        return dlen == length - 32 - clen - 8

    def _message(self, body: Any) -> RawMessage:
        if len(body) < _MSG_HEAD.size:
            raise ValueError("message record too short")
        cid, seq, log_t, pub_t = _MSG_HEAD.unpack_from(body, 0)
        ch = self.channels.get(cid)
        if ch is None:
            raise KeyError(f"message on unknown channel {cid}")
        return RawMessage(ch.topic, ch.type, log_t, pub_t, seq, bytes(body[_MSG_HEAD.size:]), ch)

    def stats(self) -> tuple[dict[int, int], int | None, int | None, ReadReport]:
        """(count per channel id, first log time, last log time, report); from the
        summary's Statistics when the file is complete, else by a full scan."""
        if self.statistics is not None and self.has_summary:
            st = self.statistics
            counts = {cid: int(n) for cid, n in st.channel_message_counts.items()}
            if st.message_count:
                return counts, st.message_start_time, st.message_end_time, ReadReport(
                    messages=st.message_count)
            return counts, None, None, ReadReport()
        if self._scan_stats is None:
            rep = ReadReport()
            counts: dict[int, int] = {}
            t0 = t1 = None
            for m in self.scan(report=rep, want_data=False):
                counts[m.channel.id] = counts.get(m.channel.id, 0) + 1
                t0 = m.log_time_ns if t0 is None else min(t0, m.log_time_ns)
                t1 = m.log_time_ns if t1 is None else max(t1, m.log_time_ns)
            self._scan_stats = (counts, t0, t1, rep)
        return self._scan_stats


# ----------------------------------------------------------------------------- bag
_SPLIT_RE = re.compile(r"_(\d+)\.mcap$")


def _file_order(p: Path) -> tuple[int, str]:
    m = _SPLIT_RE.search(p.name)
    return (int(m.group(1)) if m else 0, p.name)


class BagReader:
    """Read a rosbag2 bag folder (metadata.yaml + .mcap files) or a bare .mcap file.

    Iteration is in file order (rosbag2's default read order); ``start_ns`` is
    inclusive, ``end_ns`` exclusive. With ``tolerate_truncation=True`` (default) a cut
    file yields every message of its complete chunks, then stops; ``last_report`` says
    what was seen (and a warning is logged). With False a ``BagTruncatedError`` is raised
    at the cut (after the good messages were yielded).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.bag_metadata: dict[str, Any] | None = None
        self._claimed_compression = ""
        if not self.path.exists():
            raise BagNotFoundError(f"no such bag: {self.path}")
        if self.path.is_dir():
            files = self._files_from_metadata()
            if not files:
                files = [p for p in sorted(self.path.glob("*.mcap"), key=_file_order) if p.is_file()]
            if not files:
                raise BagNotFoundError(f"{self.path}: no .mcap file in the bag folder")
            self.files = files
        else:
            self.files = [self.path]
        mode = self._claimed_compression
        try:
            self._files = [_McapFile(p) for p in self.files]
        except BagCorruptError:
            if mode:  # a compressed file really: not MCAP until decompressed
                raise BagError(f"{self.path}: rosbag2 '{mode}' compression is not "
                               "supported (MCAP chunk compression is)") from None
            raise
        if mode:
            first = next(iter(self._files[0].scan(report=ReadReport())), None)
            if mode == "message" and first is not None and first.data[:4] == _ZSTD_MAGIC:
                raise BagError(f"{self.path}: rosbag2 'message' compression is not "
                               "supported (MCAP chunk compression is)")
            # why read on: a damaged metadata.yaml must not hide intact data
            log.warning("%s: metadata.yaml says rosbag2 '%s' compression, but the files are "
                        "plain MCAP with CDR messages; reading them", self.path, mode)
        self.last_report = ReadReport()
        self._decoders: dict[tuple[str, str, str], Callable[[bytes], Any]] = {}

    def _files_from_metadata(self) -> list[Path]:
        """The .mcap files metadata.yaml names (inside the bag folder only); [] when it is
        missing, unreadable or damaged (the folder's .mcap files are used instead)."""
        meta_path = self.path / "metadata.yaml"
        if not meta_path.is_file():
            return []
        try:
            doc = load_yaml(meta_path.read_text(encoding="utf-8"))
            info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
        except Exception:  # YAMLError, RecursionError, OSError, UnicodeDecodeError ...
            log.warning("%s: unreadable metadata.yaml, using the .mcap files", meta_path)
            return []
        if not isinstance(info, dict):
            log.warning("%s: metadata.yaml has no rosbag2_bagfile_information, using the "
                        ".mcap files", meta_path)
            return []
        self.bag_metadata = info
        mode = str(info.get("compression_mode") or "").lower()
        if mode in ("file", "message"):
            self._claimed_compression = mode  # checked against the files themselves
        rels = info.get("relative_file_paths") or []
        if not isinstance(rels, list) or not all(isinstance(r, str) for r in rels):
            log.warning("%s: relative_file_paths is not a list of names, using the .mcap files",
                        meta_path)
            return []
        files: list[Path] = []
        root = self.path.resolve()
        for rel in rels:
            p = self.path / rel
            try:
                cands = [p, p.with_suffix(".mcap")]
            except ValueError:  # '..' and the like have no suffix to change
                cands = [p]
            for cand in cands:
                if cand.is_file() and root in cand.resolve().parents:
                    files.append(cand)
                    break
        return files

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Nothing is held open between calls; kept for symmetry with BagWriter."""

    # ------------------------------------------------------------------ info
    @property
    def complete(self) -> bool:
        """Every file has its footer (it was closed properly)."""
        return all(f.complete for f in self._files)

    @property
    def profile(self) -> str:
        h = self._files[0].header
        return h[0] if h else ""

    @property
    def library(self) -> str:
        h = self._files[0].header
        return h[1] if h else ""

    @property
    def ros_distro(self) -> str:
        for f in self._files:
            sm = f.metadata.get("rosbag2", {}).get("serialized_metadata")
            if sm:
                try:
                    d = load_yaml(sm)
                    if isinstance(d, dict) and d.get("ros_distro"):
                        return str(d["ros_distro"])
                except Exception:  # YAMLError, RecursionError: a damaged record
                    pass
        if self.bag_metadata and self.bag_metadata.get("ros_distro"):
            return str(self.bag_metadata["ros_distro"])
        return ""

    def _channels(self) -> Iterator[tuple[_McapFile, ChannelInfo]]:
        for f in self._files:
            if not f.has_summary:
                f.stats()  # a scan fills the channel table
            for ch in f.channels.values():
                yield f, ch

    def topics(self) -> dict[str, str]:
        """{topic name: type name} (types as 'pkg/msg/Type')."""
        out: dict[str, str] = {}
        for _, ch in self._channels():
            out.setdefault(ch.topic, ch.type)
        return out

    def topic_info(self) -> dict[str, TopicInfo]:
        counts: dict[str, int] = {}
        first: dict[str, ChannelInfo] = {}
        for f, ch in self._channels():
            c, _, _, _ = f.stats()
            counts[ch.topic] = counts.get(ch.topic, 0) + c.get(ch.id, 0)
            first.setdefault(ch.topic, ch)
        return {
            t: TopicInfo(t, ch.type, counts[t], ch.message_encoding,
                         ch.metadata.get("offered_qos_profiles", ""), ch.type_hash,
                         ch.schema.encoding if ch.schema else "")
            for t, ch in first.items()
        }

    def schemas(self) -> dict[str, tuple[str, str]]:
        """{type name: (schema encoding, schema text)} as embedded in the bag."""
        out: dict[str, tuple[str, str]] = {}
        for _, ch in self._channels():
            if ch.schema is not None:
                out.setdefault(ch.schema.name, (ch.schema.encoding, ch.schema.data))
        return out

    def check(self, verify: bool = False) -> ReadReport:
        """Counts + truncation/corruption: trusts the summary of a closed file unless
        ``verify`` (then every chunk is decompressed and CRC-checked)."""
        total = ReadReport()
        if verify:
            for f in self._files:
                for _ in f.scan(report=total, want_data=False):
                    pass
            return total
        for f in self._files:
            _, _, _, rep = f.stats()
            total.messages += rep.messages
            total.truncated |= rep.truncated
            total.corrupt_chunks += rep.corrupt_chunks
            total.summary_damaged |= rep.summary_damaged
            total.problems += rep.problems
        return total

    @property
    def truncated(self) -> bool:
        return self.check().truncated

    @property
    def message_count(self) -> int:
        return self.check().messages

    def time_range(self) -> tuple[int | None, int | None]:
        """(first, last) log time in ns, or (None, None) for a bag without messages."""
        t0 = t1 = None
        for f in self._files:
            _, a, b, _ = f.stats()
            if a is not None:
                t0 = a if t0 is None else min(t0, a)
                t1 = b if t1 is None else max(t1, b)
        return t0, t1

    @property
    def duration_ns(self) -> int:
        t0, t1 = self.time_range()
        return 0 if t0 is None else t1 - t0

    # ------------------------------------------------------------------ iteration
    def raw_messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        tolerate_truncation: bool = True,
    ) -> Iterator[RawMessage]:
        """Like messages(), with publish time, sequence and the channel record."""
        wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
        rep = ReadReport()
        self.last_report = rep
        for f in self._files:
            yield from f.scan(wanted, start_ns, end_ns, strict=not tolerate_truncation,
                              report=rep)
        if not rep.ok:
            shown = rep.problems[:5] + ([f"{len(rep.problems) - 5} more"] if len(rep.problems) > 5 else [])
            log.warning("%s: %s; %d messages read", self.path, "; ".join(shown), rep.messages)

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        tolerate_truncation: bool = True,
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, type name, log time ns, CDR bytes) in file order."""
        for m in self.raw_messages(topics, start_ns, end_ns, tolerate_truncation):
            yield m.topic, m.type, m.log_time_ns, m.data

    def decoded(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        tolerate_truncation: bool = True,
        dynamic: bool = False,
    ) -> Iterator[tuple[str, str, int, Any]]:
        """(topic, type name, log time ns, message).

        Installed types (and the same type hash, when the bag has one) give real ROS
        message objects (rclpy deserialize); other types are decoded from the embedded
        schema into rosbags message dataclasses (attributes per field). ``dynamic=True``
        forces the generic path.
        """
        for m in self.raw_messages(topics, start_ns, end_ns, tolerate_truncation):
            try:
                dec = self.decoder_for(m.channel, dynamic)
            except BagError as exc:
                raise BagError(f"{self.path}: {exc}") from None
            try:
                msg = dec(m.data)
            except Exception as exc:  # rclpy RMWError, the dynamic decoder's struct/Unicode errors
                why = (str(exc).splitlines() or [""])[0][:200] or type(exc).__name__
                raise BagCorruptError(
                    f"{self.path}: message at log time {m.log_time_ns} on {m.topic} does not "
                    f"decode as {m.type or '?'} ({why})") from None
            yield m.topic, m.type, m.log_time_ns, msg

    def decoder_for(self, ch: ChannelInfo, dynamic: bool = False) -> Callable[[bytes], Any]:
        key = (ch.type, ch.schema.data if ch.schema else "", ch.type_hash + ("!" if dynamic else ""))
        dec = self._decoders.get(key)
        if dec is None:
            dec = _make_decoder(ch, dynamic)
            self._decoders[key] = dec
        return dec


def _installed_class(type_name: str) -> Any | None:
    try:
        return get_message(type_name)
    except Exception:  # not installed, bad name, rclpy missing
        return None


def _make_decoder(ch: ChannelInfo, dynamic: bool) -> Callable[[bytes], Any]:
    if ch.message_encoding != "cdr":
        raise BagError(f"topic {ch.topic}: cannot decode message encoding "
                       f"{ch.message_encoding!r} (only cdr)")
    cls = None if dynamic or not ch.type else _installed_class(ch.type)
    if cls is not None:
        have = installed_type_hash(ch.type)
        if ch.type_hash and have and have != ch.type_hash:
            log.warning("%s: bag type hash of %s differs from the installed one; "
                        "decoding from the embedded schema", ch.topic, ch.type)
            cls = None
    if cls is not None:
        from rclpy.serialization import deserialize_message

        def dec(data: bytes, _cls: Any = cls) -> Any:
            return deserialize_message(data, _cls)
        return dec
    if ch.schema is None or ch.schema.encoding != "ros2msg" or not ch.schema.data.strip():
        enc = ch.schema.encoding if ch.schema else "none"
        raise BagError(f"topic {ch.topic}: type {ch.type or '?'} is not installed and the bag "
                       f"has no usable ros2msg schema (schema encoding {enc!r})")
    return _schema_decoder(ch)


def _schema_decoder(ch: ChannelInfo) -> Callable[[bytes], Any]:
    """Decoder from the embedded schema: rosbags parses the text and generates the CDR
    deserialiser. Like rclpy (and unlike rosbags' own size check) it ignores bytes after
    the message, so a payload padded by a foreign writer still decodes."""
    import struct

    from rosbags.serde import SerdeError

    try:
        store = schema_typestore(ch.schema.name, ch.schema.data)
    except BagError as exc:
        raise BagError(f"topic {ch.topic}: embedded schema of {ch.type}: {exc}") from None
    msgdef = store.get_msgdef(normalize_type_name(ch.schema.name))
    funcs = (msgdef.deserialize_cdr_be, msgdef.deserialize_cdr_le)

    def dec(data: bytes) -> Any:
        buf = memoryview(data)
        if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
            raise ValueError("not a CDR payload (bad encapsulation header)")
        try:
            msg, pos = funcs[buf[1]](buf[4:], 0, msgdef.cls, store)
        except (SerdeError, struct.error) as exc:
            raise ValueError(f"data does not match the schema ({exc})") from None
        if 4 + pos > len(buf):
            raise ValueError("data shorter than the schema requires")
        return msg
    return dec


# ----------------------------------------------------------------------------- plain data
def to_plain(obj: Any, max_array: int | None = None) -> Any:
    """ROS message / generic decoded object -> dicts, lists and scalars (for YAML/JSON).

    Arrays longer than ``max_array`` are shown as '<N items: first, ...>' strings.
    """
    fields = _fields_of(obj)
    if fields is not None:
        return {name: to_plain(getattr(obj, name), max_array) for name in fields}
    if isinstance(obj, (bytes, bytearray, memoryview)):
        obj = list(bytes(obj))
    elif hasattr(obj, "tolist") and not isinstance(obj, (str, int, float, bool)):
        obj = obj.tolist()  # numpy arrays and scalars
    elif type(obj).__name__ == "array" and hasattr(obj, "typecode"):
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        if max_array is not None and len(obj) > max_array:
            head = ", ".join(repr(to_plain(x, max_array)) for x in obj[:min(max_array, 8)])
            return f"<{len(obj)} items: {head}, ...>"
        return [to_plain(x, max_array) for x in obj]
    return obj


def _fields_of(obj: Any) -> list[str] | None:
    if hasattr(obj, "get_fields_and_field_types") and callable(obj.get_fields_and_field_types):
        return list(obj.get_fields_and_field_types().keys())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):  # rosbags message
        return [f.name for f in dataclasses.fields(obj) if f.name != "__msgtype__" and not f.name.isupper()]
    return None
