"""Mutated-bag campaign: bit flips, truncations, wrong schemas and metadata fed to the reader
and to the player's bag-loading path, each in a child process with a wall and memory limit.

Why: a bag is input from disk, written by a recorder that may have been killed, copied
over a flaky link or produced by another tool. Whatever is in it, the reader and the
player must end with the data (``ok``), the readable part plus a logged warning
(``partial``), or one clear line naming the file and what is wrong (``rejected``: a
``BagError``) -- never a traceback, a signal, a hang or a memory blow-up. Each mutated
bag runs in a forked child with ``RLIMIT_AS`` and a wall limit, so a failure is counted,
not suffered.

Outcomes (``FAILURES`` are the ones that must not happen):

- ``ok``: opened, listed, every message decoded (reader) or every message the player
  would publish deserialises as its installed type (player);
- ``partial``: as ok, and the damage was reported (one warning line per problem);
- ``rejected``: a ``BagError`` whose message is one line naming the bag;
- ``unclear``: a ``BagError`` with an empty, multi-line or file-less message;
- ``crashed``: any other exception (a traceback), or the child died from a signal;
- ``hung``: no answer within ``timeout_s`` (or the player would idle longer than that);
- ``memory``: ``MemoryError`` under the address-space limit;
- ``lost``: messages that lie wholly before the damage were not all read (reader) or
  not all copied (``recover``, the third target: its output must read back whole);
- ``bad_output``: the player would publish bytes that do not deserialise as their type.

``python -m offline.bag_fuzz --n 60 --json out.json`` (or ``scripts/fuzz_bags.py``, which
writes ``benchmarks/bag_fuzz.txt``). ``run_campaign`` forks, so it must be called from a
process with a single thread (a fresh interpreter, not a test process that ran DDS).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

__all__ = ["FuzzSettings", "Case", "Result", "KINDS", "FAILURES", "make_seeds", "make_cases",
           "run_campaign", "run_player_process", "summarize"]

T0 = 1_712_345_678_000_000_000
MAGIC = b"\x89MCAP0\r\n"
OUTCOMES = ("ok", "partial", "rejected", "unclear", "crashed", "hung", "memory", "lost",
            "bad_output")
FAILURES = frozenset({"unclear", "crashed", "hung", "memory", "lost", "bad_output"})


@dataclass
class FuzzSettings:
    """One campaign: how many bags, which seed, and the limits of each child."""

    n: int = 1000
    seed: int = 1
    timeout_s: float = 10.0
    mem_limit_bytes: int = 2 << 30
    workers: int = 1
    player_sample: int = 10  # mutated bags also run through a real bag_player process
    targets: tuple[str, ...] = ("reader", "player", "recover")
    workdir: Path | None = None  # None: a temporary folder, removed at the end
    keep: bool = False


@dataclass
class Case:
    index: int
    kind: str
    seed: str
    detail: str
    path: str
    intact_min: int | None = None  # messages wholly before the damage (must be read)


@dataclass
class Result:
    index: int
    kind: str
    target: str  # reader | player | player_process
    outcome: str
    message: str = ""
    messages: int = 0
    wall_s: float = 0.0
    peak_rss_kb: int = 0
    detail: str = ""


# ----------------------------------------------------------------------------- seed bags
@dataclass
class Seed:
    """A small valid bag and its record layout (where the header, chunks, summary are)."""

    name: str
    path: Path  # bag folder
    mcap_name: str
    data: bytes
    metadata: str
    messages: list[tuple[str, str, int, bytes]]
    records: list[tuple[int, int, int]] = field(default_factory=list)  # (offset, op, length)
    chunk_msgs: dict[int, int] = field(default_factory=dict)  # chunk offset -> messages
    summary_start: int | None = None

    @property
    def header_end(self) -> int:
        return 8 + 9 + self.records[0][2]

    def intact_before(self, offset: int) -> int:
        """Messages in chunks that end at or before ``offset``."""
        ends = {off: off + 9 + ln for off, op, ln in self.records if op == 6}
        return sum(n for off, n in self.chunk_msgs.items() if ends[off] <= offset)


def _seed_messages() -> list[tuple[str, str, int, Any]]:
    """Images, joint states, strings (empty, unicode, long) and a lapcam type, 0.3 s."""
    from builtin_interfaces.msg import Time
    from lapcam_msgs.msg import DirectionCommand
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Header, String

    rng = random.Random(5)
    out: list[tuple[str, str, int, Any]] = []
    for i in range(6):
        img = Image(header=Header(stamp=Time(sec=1712345678, nanosec=i * 50_000_000),
                                  frame_id="camera_optical"),
                    height=24, width=32, encoding="rgb8", is_bigendian=0, step=96)
        img.data = bytes(rng.randrange(256) for _ in range(32 * 24 * 3))
        out.append(("/camera/image_raw", "sensor_msgs/msg/Image", T0 + i * 50_000_000, img))
    for i in range(30):
        js = JointState(header=Header(stamp=Time(sec=5, nanosec=i)),
                        name=[f"joint{k}" for k in range(1, 8)],
                        position=[rng.uniform(-1, 1) for _ in range(7)],
                        velocity=[0.1 * k for k in range(7)], effort=[])
        out.append(("/joint_states", "sensor_msgs/msg/JointState", T0 + 1000 + i * 10_000_000, js))
    texts = ["", "hold", "ünïcødé ✓", "x" * 3000] + [f"status {i}" for i in range(16)]
    for i, text in enumerate(texts):
        out.append(("/lapcam/text", "std_msgs/msg/String", T0 + 2000 + i * 15_000_000,
                    String(data=text)))
    for i in range(4):
        d = DirectionCommand(header=Header(stamp=Time(sec=7, nanosec=i)), du=-1, dv=1,
                             strategy_name=f"s{i}", prob_u=[0.25, 0.5, 0.25], ttl=0.5)
        out.append(("/lapcam/direction", "lapcam_msgs/msg/DirectionCommand",
                    T0 + 3000 + i * 70_000_000, d))
    out.sort(key=lambda x: x[2])
    return out


def _layout(data: bytes) -> tuple[list[tuple[int, int, int]], int | None]:
    recs, pos = [], 8
    summary_start = None
    if len(data) >= 8 + 29 + 8 and data[-8:] == MAGIC:
        summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0] or None
    while pos + 9 <= len(data) - (8 if data[-8:] == MAGIC else 0):
        op, ln = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + ln > len(data):
            break
        recs.append((pos, op, ln))
        pos += 9 + ln
        if op == 2:
            break
    return recs, summary_start


def make_seeds(workdir: Path) -> list[Seed]:
    """Valid bags written by BagWriter: zstd, uncompressed and lz4 chunks, and an unclosed
    one (the zstd bag cut after its last chunk, as a killed recorder leaves it)."""
    from rclpy.serialization import serialize_message

    from lapcam_nodes.bag.reader import _parse_chunk
    from lapcam_nodes.bag.writer import BagWriter

    msgs = [(t, ty, ts, serialize_message(m)) for t, ty, ts, m in _seed_messages()]
    seeds: list[Seed] = []
    base = workdir / "seeds"
    base.mkdir(parents=True, exist_ok=True)
    for name, comp in (("zstd", "zstd"), ("none", "none"), ("lz4", "lz4")):
        bag = base / name
        if bag.exists():
            shutil.rmtree(bag)
        with BagWriter(bag, compression=comp, chunk_size=4096, flush_interval_s=None) as w:
            for t, ty in dict((t, ty) for t, ty, _, _ in msgs).items():
                w.add_topic(t, ty, None)
            for t, _, ts, d in msgs:
                w.write(t, d, ts)
        mcap = bag / f"{name}_0.mcap"
        seeds.append(Seed(name, bag, mcap.name, mcap.read_bytes(),
                          (bag / "metadata.yaml").read_text(), msgs))
    z = seeds[0]
    recs, _ = _layout(z.data)
    last_chunk_end = max(off + 9 + ln for off, op, ln in recs if op == 6)
    cut = z.data[:last_chunk_end]
    bag = base / "unclosed"
    if bag.exists():
        shutil.rmtree(bag)
    bag.mkdir()
    (bag / "zstd_0.mcap").write_bytes(cut)
    prov = z.metadata.replace("custom_data: null", "custom_data:\n    lapcam.provisional: 'true'")
    (bag / "metadata.yaml").write_text(prov)
    seeds.append(Seed("unclosed", bag, "zstd_0.mcap", cut, prov, msgs))
    for s in seeds:
        s.records, s.summary_start = _layout(s.data)
        for off, op, ln in s.records:
            if op == 6:
                _, _, inner = _parse_chunk(s.data[off + 9:off + 9 + ln])
                s.chunk_msgs[off] = sum(1 for o, _ in inner if o == 5)
        assert sum(s.chunk_msgs.values()) == len(msgs), s.name
    return seeds


# ----------------------------------------------------------------------------- mutations
def _flip(data: bytearray, rng: random.Random, lo: int, hi: int, nbits: int) -> list[int]:
    hi = max(lo + 1, min(hi, len(data)))
    offs = []
    for _ in range(nbits):
        off = rng.randrange(lo, hi)
        data[off] ^= 1 << rng.randrange(8)
        offs.append(off)
    return offs


def _put(seed: Seed, out: Path, data: bytes, metadata: str | None = None) -> Path:
    out.mkdir(parents=True)
    (out / seed.mcap_name).write_bytes(data)
    (out / "metadata.yaml").write_text(seed.metadata if metadata is None else metadata)
    return out


def _flip_in(seed: Seed, rng: random.Random, out: Path, lo: int, hi: int, what: str,
             nbits: int | None = None) -> tuple[Path, str, int | None]:
    data = bytearray(seed.data)
    offs = _flip(data, rng, lo, hi, nbits or rng.choice((1, 1, 2, 3, 8)))
    return _put(seed, out, bytes(data)), f"{what}: bits at {offs}", seed.intact_before(min(offs))


def m_flip_header(seed: Seed, rng: random.Random, out: Path):
    return _flip_in(seed, rng, out, 0, seed.header_end, "magic/header")


def m_flip_records(seed: Seed, rng: random.Random, out: Path):
    recs = [r for r in seed.records[1:] if r[1] not in (6, 2) and
            (seed.summary_start is None or r[0] < seed.summary_start)]
    off, op, ln = rng.choice(recs)
    return _flip_in(seed, rng, out, off, off + 9 + ln, f"data-section record op {op}")


def m_flip_chunk_header(seed: Seed, rng: random.Random, out: Path):
    off, op, ln = rng.choice([r for r in seed.records if r[1] == 6])
    # opcode, length, start/end time, uncompressed size, CRC, compression, data length
    data = seed.data
    clen = struct.unpack_from("<I", data, off + 9 + 28)[0]
    return _flip_in(seed, rng, out, off, off + 9 + 32 + clen + 8, "chunk header fields")


def m_flip_chunk_data(seed: Seed, rng: random.Random, out: Path):
    off, op, ln = rng.choice([r for r in seed.records if r[1] == 6])
    clen = struct.unpack_from("<I", seed.data, off + 9 + 28)[0]
    return _flip_in(seed, rng, out, off + 9 + 32 + clen + 8, off + 9 + ln, "chunk payload")


def m_flip_summary(seed: Seed, rng: random.Random, out: Path):
    if seed.summary_start is None:  # unclosed seed: its tail (message indexes)
        lo = max(off for off, op, _ in seed.records if op == 6)
        return _flip_in(seed, rng, out, lo, len(seed.data), "tail of an unclosed bag")
    return _flip_in(seed, rng, out, seed.summary_start, len(seed.data) - 37, "summary section")


def m_flip_footer(seed: Seed, rng: random.Random, out: Path):
    return _flip_in(seed, rng, out, len(seed.data) - 37, len(seed.data), "footer/magic")


def m_flip_random(seed: Seed, rng: random.Random, out: Path):
    return _flip_in(seed, rng, out, 0, len(seed.data), "anywhere",
                    nbits=rng.choice((1, 4, 16, 64)))


def m_length_field(seed: Seed, rng: random.Random, out: Path):
    """A record length (or a chunk's size fields) set to an extreme value."""
    data = bytearray(seed.data)
    off, op, ln = rng.choice(seed.records[1:] or seed.records)
    choices = [0, 1, ln - 1, ln + 1, len(data), 2**31, 2**32 - 1, 2**63, 2**64 - 1,
               rng.randrange(2**64)]
    value = rng.choice(choices)
    where = "record length"
    field_off = off + 1
    if op == 6 and rng.random() < 0.6:
        field_off, where = rng.choice([(off + 9 + 16, "chunk uncompressed size"),
                                       (off + 9 + 28, "chunk compression length"),
                                       (off + 9 + 32 + struct.unpack_from("<I", data, off + 37)[0],
                                        "chunk data length")])
        if where == "chunk compression length":
            struct.pack_into("<I", data, field_off, value & 0xFFFFFFFF)
        else:
            struct.pack_into("<Q", data, field_off, value)
    else:
        struct.pack_into("<Q", data, field_off, value)
    return (_put(seed, out, bytes(data)), f"{where} of op {op} at {off} := {value}",
            seed.intact_before(off))


def m_truncate(seed: Seed, rng: random.Random, out: Path):
    cut = rng.choice((rng.randrange(0, len(seed.data) + 1), rng.randrange(0, 64),
                      rng.randrange(len(seed.data) // 2, len(seed.data))))
    z = seed.metadata.replace("custom_data: null",
                              "custom_data:\n    lapcam.provisional: 'true'")
    return _put(seed, out, seed.data[:cut], z), f"cut at {cut} of {len(seed.data)}", \
        seed.intact_before(cut)


def m_truncate_flip(seed: Seed, rng: random.Random, out: Path):
    cut = rng.randrange(seed.header_end, len(seed.data))
    data = bytearray(seed.data[:cut])
    offs = _flip(data, rng, seed.header_end, cut, rng.choice((1, 2, 8)))
    return _put(seed, out, bytes(data)), f"cut at {cut}, bits at {offs}", \
        seed.intact_before(min(offs))


def m_structure(seed: Seed, rng: random.Random, out: Path):
    """Records moved, doubled, dropped or inserted (each record itself intact)."""
    recs = seed.records
    chunks = [r for r in recs if r[1] == 6]
    data = seed.data
    piece = lambda r: data[r[0]:r[0] + 9 + r[2]]  # noqa: E731
    what = rng.choice(("dup_chunk", "swap_chunks", "drop_chunk", "unknown_op", "zero_len",
                       "second_header", "junk_after_end", "garbage_between"))
    c = rng.choice(chunks)
    end_c = c[0] + 9 + c[2]
    if what == "dup_chunk":
        new = data[:end_c] + piece(c) + data[end_c:]
    elif what == "swap_chunks":
        a, b = sorted(rng.sample(chunks, 2))
        new = (data[:a[0]] + piece(b) + data[a[0] + 9 + a[2]:b[0]] + piece(a)
               + data[b[0] + 9 + b[2]:])
    elif what == "drop_chunk":
        new = data[:c[0]] + data[end_c:]
    elif what == "unknown_op":
        new = data[:end_c] + struct.pack("<BQ", rng.choice((0, 16, 0x80, 0xFF)), 5) + b"abcde" \
            + data[end_c:]
    elif what == "zero_len":
        new = data[:end_c] + struct.pack("<BQ", rng.randrange(1, 16), 0) + data[end_c:]
    elif what == "second_header":
        new = data[:end_c] + data[8:seed.header_end] + data[end_c:]
    elif what == "junk_after_end":
        new = data + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
    else:
        new = data[:end_c] + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))) \
            + data[end_c:]
    # chunks before the edit point are untouched (a swap moves a's slot: before a)
    edit = c[0] if what in ("dup_chunk", "drop_chunk") else end_c
    if what == "swap_chunks":
        edit = a[0]
    if what == "junk_after_end":
        edit = len(data)
    return _put(seed, out, new), what, seed.intact_before(edit)


# -- schema / encoding mutations: bags written with mcap's Writer so anything can be said
def _raw_bag(seed: Seed, out: Path, topics: dict[str, dict[str, Any]],
             messages: list[tuple[str, int, bytes]], compression: str = "zstd") -> Path:
    from mcap.writer import CompressionType, Writer

    from lapcam_nodes.bag.writer import LIBRARY, build_metadata, write_metadata_yaml

    out.mkdir(parents=True)
    fname = f"{out.name}_0.mcap"
    comp = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE,
            "lz4": CompressionType.LZ4}[compression]
    with open(out / fname, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=comp)
        w.start(profile="ros2", library=LIBRARY)
        ids = {}
        for name, t in topics.items():
            sid = 0
            if t.get("schema", True):
                sid = w.register_schema(name=t["schema_name"], encoding=t["schema_encoding"],
                                        data=t["schema_data"])
            if "schema_id" in t:
                sid = t["schema_id"]
            ids[name] = w.register_channel(topic=name, message_encoding=t["message_encoding"],
                                           schema_id=sid, metadata=t["metadata"])
        for name, ts, d in messages:
            w.add_message(channel_id=ids[name], log_time=ts, publish_time=ts, data=d)
        w.finish()
    write_metadata_yaml(out / "metadata.yaml", build_metadata(
        file_name=fname, topics=[{"name": n, "type": t["schema_name"], "offered_qos_profiles": [],
                                  "message_count": 0} for n, t in topics.items()],
        start_ns=T0, duration_ns=0, message_count=len(messages)))
    return out


def _topic_table(seed: Seed) -> dict[str, dict[str, Any]]:
    from lapcam_nodes.bag.schema import installed_type_hash, schema_text

    table = {}
    for t, ty, _, _ in seed.messages:
        if t not in table:
            table[t] = {"schema_name": ty, "schema_encoding": "ros2msg",
                        "schema_data": schema_text(ty).encode(), "message_encoding": "cdr",
                        "metadata": {"offered_qos_profiles": "", "topic_type_hash":
                                     installed_type_hash(ty)}, "type": ty}
    return table


def _garbage_text(rng: random.Random, real: str) -> bytes:
    choice = rng.randrange(9)
    if choice == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 400)))
    if choice == 1:
        return real[:rng.randrange(len(real))].encode()
    if choice == 2:
        lines = real.split("\n")
        rng.shuffle(lines)
        return "\n".join(lines).encode()
    if choice == 3:
        return b"uint8[4000000000] huge\nstring[] names\n"
    if choice == 4:
        return ("Inner a\n" + "=" * 80 + "\nMSG: nopkg/Inner\nInner b\n").encode()
    if choice == 5:
        return b"\n".join(b"%s f%d" % (rng.choice([b"float64", b"string", b"what?", b"int8[-3]",
                                                    b"uint8[]", b"bool[<=2]"]), i)
                          for i in range(rng.randrange(1, 20)))
    if choice == 6:
        return ("=" * 80 + "\nMSG: \n").encode() * 3
    if choice == 7:  # deep chain of nested types
        parts = ["A0 x"]
        for i in range(1, 300):
            parts.append("=" * 80 + f"\nMSG: p/A{i - 1}\nA{i} x")
        return "\n".join(parts).encode()
    b = bytearray(real.encode())
    _flip(b, rng, 0, len(b), rng.choice((1, 4, 16)))
    return bytes(b)


def _schema_case(seed: Seed, rng: random.Random, out: Path, kind: str):
    table = _topic_table(seed)
    names = list(table)
    victim = rng.choice(names)
    t = table[victim]
    uninstalled = rng.random() < 0.5  # force the embedded-schema (dynamic) decoder
    detail = ""
    if kind == "schema_name":
        new = rng.choice(["nonexistent_pkg/msg/Nope", "", "not a type", "a/b/c/d", "../x/y",
                          "std_msgs/msg/String", "sensor_msgs/msg/Image", "std_msgs/Strin\u00e9",
                          "os/path/join", "a" * 300, "sensor_msgs/msg/JointState"])
        t["schema_name"] = new
        detail = f"{victim}: schema name {new!r}"
        uninstalled = False
    elif kind == "schema_garbage":
        t["schema_data"] = _garbage_text(rng, t["schema_data"].decode())
        detail = f"{victim}: garbage ros2msg ({len(t['schema_data'])} bytes)"
    elif kind == "schema_mismatch":
        other = rng.choice([n for n in names if table[n]["type"] != t["type"]])
        sub = rng.randrange(3)
        if sub == 0:  # name says one installed type, data is another
            t["schema_name"] = table[other]["type"]
            t["schema_data"] = table[other]["schema_data"]
            t["metadata"] = dict(table[other]["metadata"])
            uninstalled = False
            detail = f"{victim}: data {t['type']} labelled {t['schema_name']}"
        elif sub == 1:  # right name, another type's text
            t["schema_data"] = table[other]["schema_data"]
            detail = f"{victim}: {t['type']} with the schema text of {table[other]['type']}"
        else:  # type hash that is not the installed one
            t["metadata"]["topic_type_hash"] = "RIHS01_" + "%064x" % rng.randrange(2**256)
            detail = f"{victim}: wrong type hash"
            uninstalled = False
    else:  # schema_encoding
        sub = rng.randrange(4)
        if sub == 0:
            t["schema_encoding"] = rng.choice(["jsonschema", "protobuf", "", "ros2idl", "ROS2MSG"])
            detail = f"{victim}: schema encoding {t['schema_encoding']!r}"
        elif sub == 1:
            t["message_encoding"] = rng.choice(["json", "", "protobuf", "cdr2", "CDR"])
            detail = f"{victim}: message encoding {t['message_encoding']!r}"
            uninstalled = False
        elif sub == 2:
            t["schema"] = False
            detail = f"{victim}: no schema (schema id 0)"
        else:
            t["schema_id"] = 99
            detail = f"{victim}: channel points at missing schema 99"
    if uninstalled and t["schema_name"] == t["type"]:
        # an uninstalled name: only the embedded (damaged) text can decode it
        t["schema_name"] = "fuzzed_pkg/msg/" + t["type"].rsplit("/", 1)[1]
        t["metadata"]["topic_type_hash"] = ""
        detail += " (type not installed)"
    msgs = [(tp, ts, d) for tp, _, ts, d in seed.messages]
    comp = rng.choice(("zstd", "none"))
    return _raw_bag(seed, out, table, msgs, comp), detail + f", {comp}", None


def m_schema_name(seed, rng, out):
    return _schema_case(seed, rng, out, "schema_name")


def m_schema_garbage(seed, rng, out):
    return _schema_case(seed, rng, out, "schema_garbage")


def m_schema_mismatch(seed, rng, out):
    return _schema_case(seed, rng, out, "schema_mismatch")


def m_schema_encoding(seed, rng, out):
    return _schema_case(seed, rng, out, "schema_encoding")


def m_cdr_garbage(seed: Seed, rng: random.Random, out: Path):
    """Valid framing and CRCs around message payloads that are not their type."""
    table = _topic_table(seed)
    victim = rng.choice(list(table))
    sub = rng.randrange(4)
    msgs = []
    for tp, _, ts, d in seed.messages:
        if tp == victim:
            b = bytearray(d)
            if sub == 0:
                b = bytearray(rng.randrange(256) for _ in range(rng.randrange(0, 64)))
            elif sub == 1:
                b = b[:rng.randrange(len(b) + 1)]
            elif sub == 2:
                _flip(b, rng, 0, len(b), rng.choice((1, 4)))
            else:  # every aligned uint32 that could be a length -> huge
                for k in range(4, len(b) - 3, 4):
                    if rng.random() < 0.3:
                        struct.pack_into("<I", b, k, rng.choice((0xFFFFFFFF, 0x7FFFFFFF, 1 << 28)))
            d = bytes(b)
        msgs.append((tp, ts, d))
    what = ["random bytes", "truncated", "bit flips", "huge lengths"][sub]
    if rng.random() < 0.4:
        t = table[victim]
        t["schema_name"] = "fuzzed_pkg/msg/" + t["type"].rsplit("/", 1)[1]
        t["metadata"]["topic_type_hash"] = ""
        what += " (type not installed)"
    return _raw_bag(seed, out, table, msgs, rng.choice(("zstd", "none"))), \
        f"{victim}: {what}", None


def m_metadata(seed: Seed, rng: random.Random, out: Path):
    import yaml

    doc = yaml.safe_load(seed.metadata)
    info = doc["rosbag2_bagfile_information"]
    sub = rng.randrange(14)
    text: str | bytes
    if sub == 0:
        text = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        what = "random bytes"
    elif sub == 1:
        text = seed.metadata[:rng.randrange(len(seed.metadata))]
        what = "cut"
    elif sub == 2:
        text = "- a\n- b\n"
        what = "a list"
    elif sub == 3:
        text = "rosbag2_bagfile_information: 5\n"
        what = "info is a number"
    elif sub == 4:
        info["relative_file_paths"] = rng.choice([5, "zz", [5, None], {"a": 1}, [""], ["."]])
        text, what = yaml.safe_dump(doc), f"relative_file_paths {info['relative_file_paths']!r}"
    elif sub == 5:
        info["relative_file_paths"] = [rng.choice(["missing_0.mcap", "../../etc/passwd",
                                                   "/etc/hostname", "/dev/zero", "..", "/"])]
        text, what = yaml.safe_dump(doc), f"relative_file_paths {info['relative_file_paths']!r}"
    elif sub == 6:
        info["compression_mode"] = rng.choice(["file", "message", 7, ["x"]])
        info["compression_format"] = "zstd"
        text, what = yaml.safe_dump(doc), f"compression_mode {info['compression_mode']!r}"
    elif sub == 7:
        info["topics_with_message_count"] = "garbage"
        info["duration"] = -5
        info["message_count"] = "many"
        text, what = yaml.safe_dump(doc), "wrong field types"
    elif sub == 8:
        text = "a: &a [*a]\n"  # recursive alias
        what = "recursive alias"
    elif sub == 9:
        text = "x: " + "[" * 5000 + "]" * 5000 + "\n"
        what = "deeply nested"
    elif sub == 10:
        text = "rosbag2_bagfile_information: !!python/object/apply:os.system ['true']\n"
        what = "python tag"
    elif sub == 11:
        text = ""
        what = "empty"
    elif sub == 12:
        info["custom_data"] = {"lapcam.recorder": "{not json"}
        info["ros_distro"] = ["x"]
        text, what = yaml.safe_dump(doc), "custom_data and ros_distro wrong"
    else:
        what = "metadata.yaml is a folder"
        text = ""
    out.mkdir(parents=True)
    (out / seed.mcap_name).write_bytes(seed.data)
    if what == "metadata.yaml is a folder":
        (out / "metadata.yaml").mkdir()
    elif isinstance(text, bytes):
        (out / "metadata.yaml").write_bytes(text)
    else:
        (out / "metadata.yaml").write_text(text)
    return out, what, len(seed.messages)


def m_empty(seed: Seed, rng: random.Random, out: Path):
    sub = rng.randrange(9)
    out.mkdir(parents=True)
    if sub == 0:
        (out / seed.mcap_name).write_bytes(b"")
        what = "empty .mcap"
    elif sub == 1:
        (out / seed.mcap_name).write_bytes(MAGIC)
        what = "magic only"
    elif sub == 2:
        (out / seed.mcap_name).write_bytes(seed.data[:seed.header_end])
        what = "header only"
    elif sub == 3:
        (out / "metadata.yaml").write_text(seed.metadata)
        what = "metadata.yaml, no .mcap"
    elif sub == 4:
        what = "empty folder"
    elif sub == 5:
        (out / seed.mcap_name).mkdir()
        (out / "metadata.yaml").write_text(seed.metadata)
        what = ".mcap is a folder"
    elif sub == 6:
        (out / seed.mcap_name).symlink_to(out / "nowhere.mcap")
        what = "dangling .mcap link"
    elif sub == 7:
        (out / "notes.txt").write_text("not a bag")
        what = "folder of other files"
    else:
        (out / seed.mcap_name).write_bytes(seed.data[:8] + seed.data[-37:])
        what = "header missing, footer only"
    return out, what, None


MUTATIONS: dict[str, Callable[[Seed, random.Random, Path], tuple[Path, str, int | None]]] = {
    "flip_header": m_flip_header,
    "flip_records": m_flip_records,
    "flip_chunk_header": m_flip_chunk_header,
    "flip_chunk_data": m_flip_chunk_data,
    "flip_summary": m_flip_summary,
    "flip_footer": m_flip_footer,
    "flip_random": m_flip_random,
    "length_field": m_length_field,
    "truncate": m_truncate,
    "truncate_flip": m_truncate_flip,
    "structure": m_structure,
    "schema_name": m_schema_name,
    "schema_garbage": m_schema_garbage,
    "schema_mismatch": m_schema_mismatch,
    "schema_encoding": m_schema_encoding,
    "cdr_garbage": m_cdr_garbage,
    "metadata": m_metadata,
    "empty": m_empty,
}
KINDS = tuple(MUTATIONS)


def make_cases(seeds: list[Seed], n: int, seed: int, outdir: Path) -> list[Case]:
    """``n`` mutated bags, the kinds in turn (every kind equally often), seeds at random."""
    rng = random.Random(seed)
    if outdir.exists():
        shutil.rmtree(outdir)
    cases = []
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        s = rng.choice(seeds)
        sub = random.Random(rng.randrange(2**63))
        path, detail, intact = MUTATIONS[kind](s, sub, outdir / f"b{i:04d}")
        cases.append(Case(i, kind, s.name, detail, str(path), intact))
    return cases


# ----------------------------------------------------------------------------- children
def _one_line_naming(msg: str, path: str) -> bool:
    p = Path(path)
    return bool(msg) and "\n" not in msg.strip() and (str(p) in msg or p.name in msg)


def _target_reader(path: str, box: dict[str, Any]) -> str:
    from lapcam_nodes.bag.reader import BagReader

    r = BagReader(path)
    r.topics()
    r.topic_info()
    r.time_range()
    for _ in r.decoded():
        box["messages"] += 1
    probs = r.last_report.problems
    box["message"] = "; ".join(probs)[:500]
    return "partial" if probs else "ok"


def _target_player(path: str, box: dict[str, Any]) -> str:
    from rclpy.serialization import deserialize_message

    from lapcam_nodes.bag_player import load_bag

    plan = load_bag(path)
    warnings = list(plan.warnings)
    first = None
    for topic, _typ, t_ns, data in plan.messages():
        try:
            deserialize_message(data, plan.topics[topic].cls)
        except Exception as exc:  # what a subscriber would hit
            box["message"] = f"{topic}: published bytes do not deserialise ({exc})"[:500]
            return "bad_output"
        first = t_ns if first is None else first
        box["messages"] += 1
        if (t_ns - plan.t_first) * 1e-9 > 10.0:
            box["message"] = f"player would wait {(t_ns - plan.t_first) * 1e-9:.0f} s"
            return "hung"
    warnings += plan.reader.last_report.problems
    box["message"] = "; ".join(warnings)[:500]
    return "partial" if warnings else "ok"


def _target_recover(path: str, box: dict[str, Any]) -> str:
    """recover() into a new bag, which must then read back whole and closed."""
    from lapcam_nodes.bag.reader import BagReader
    from lapcam_nodes.bag.recover import recover

    out = Path(tempfile.mkdtemp(prefix="lapcam-fuzz-recover-")) / "out"
    try:
        rep = recover(path, out)
        box["messages"] = rep.messages
        back = BagReader(out)
        n = sum(1 for _ in back.messages())
        if not back.complete or n != rep.messages or not back.last_report.ok:
            box["message"] = f"recovered bag reads back {n} of {rep.messages} messages"
            return "crashed"
        box["message"] = "; ".join(rep.problems)[:500]
        return "partial" if rep.problems else "ok"
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)


TARGETS = {"reader": _target_reader, "player": _target_player, "recover": _target_recover}


def _child(target: str, path: str, mem: int, wfd: int, timeout_s: float) -> None:
    """In the forked child: limit memory, run, send one JSON result, _exit. The alarm ends
    a child whose parent died before it could kill it at the wall limit."""
    box: dict[str, Any] = {"messages": 0, "message": ""}
    try:
        signal.alarm(int(timeout_s) + 5)
        resource.setrlimit(resource.RLIMIT_AS, (mem, mem))
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)  # logging's warnings (one line each) are not the verdict
        from lapcam_nodes.bag.schema import BagError

        try:
            outcome = TARGETS[target](path, box)
        except BagError as exc:
            msg = str(exc)
            box["message"] = msg[:500]
            outcome = "rejected" if _one_line_naming(msg, path) else "unclear"
        except MemoryError:
            outcome = "memory"
            box["message"] = "MemoryError"
        except BaseException as exc:  # noqa: BLE001 - that is what we count
            outcome = "crashed"
            box["message"] = (f"{type(exc).__name__}: {exc} | "
                              + traceback.format_exc(limit=-3).replace("\n", " | "))[:1500]
        box["outcome"] = outcome
        box["peak_rss_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        os.write(wfd, json.dumps(box).encode()[:60000])
    finally:
        os._exit(0)


def _vm_hwm_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def run_children(jobs: list[tuple[Case, str]], settings: FuzzSettings,
                 progress: Callable[[int, int], None] | None = None) -> list[Result]:
    """Each (case, target) in a forked child, ``settings.workers`` at a time."""
    import threading

    # idle native pools (OpenBLAS, rcl's logging) survive a fork; a Python thread or a
    # live DDS participant could hold a lock the child then needs
    if threading.active_count() > 1:
        raise RuntimeError("run_children forks: call it from a process without Python threads")
    pending = list(jobs)
    running: dict[int, tuple[Case, str, int, float, bytearray]] = {}  # rfd -> ...
    pids: dict[int, int] = {}
    results: list[Result] = []
    total = len(jobs)
    while pending or running:
        while pending and len(running) < max(1, settings.workers):
            case, target = pending.pop(0)
            r, w = os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(r)
                _child(target, case.path, settings.mem_limit_bytes, w, settings.timeout_s)
            os.close(w)
            running[r] = (case, target, pid, time.monotonic(), bytearray())
            pids[r] = pid
        now = time.monotonic()
        next_deadline = min(t0 + settings.timeout_s for _, _, _, t0, _ in running.values())
        ready, _, _ = select.select(list(running), [], [], max(0.0, next_deadline - now))
        done: list[tuple[int, bool]] = []
        for r in ready:
            chunk = os.read(r, 65536)
            if chunk:
                running[r][4].extend(chunk)
            else:
                done.append((r, False))
        now = time.monotonic()
        for r, (case, target, pid, t0, buf) in running.items():
            if now - t0 > settings.timeout_s and r not in [d[0] for d in done]:
                done.append((r, True))
        for r, timed_out in done:
            case, target, pid, t0, buf = running.pop(r)
            hwm = 0
            if timed_out:
                hwm = _vm_hwm_kb(pid)
                os.kill(pid, signal.SIGKILL)
            _, status, ru = os.wait4(pid, 0)
            os.close(r)
            wall = time.monotonic() - t0
            res = Result(case.index, case.kind, target, "crashed", wall_s=round(wall, 3),
                         peak_rss_kb=max(hwm, ru.ru_maxrss), detail=case.detail)
            if timed_out:
                res.outcome, res.message = "hung", f"no answer in {settings.timeout_s:.0f} s"
            elif buf:
                box = json.loads(bytes(buf))
                res.outcome, res.message = box["outcome"], box["message"]
                res.messages = int(box["messages"])
                if (res.outcome in ("ok", "partial", "rejected") and target in ("reader", "recover")
                        and case.intact_min and res.messages < case.intact_min):
                    res.message = (f"read {res.messages} of the {case.intact_min} messages "
                                   f"before the damage; " + res.message)[:500]
                    res.outcome = "lost"
            else:
                sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
                res.message = (f"child died from signal {sig}" if sig
                               else f"child exited {os.WEXITSTATUS(status)} without a result")
            results.append(res)
            if progress:
                progress(len(results), total)
    results.sort(key=lambda x: (x.index, x.target))
    return results


# ----------------------------------------------------------------------------- real player
def run_player_process(path: str, env: dict[str, str], timeout_s: float = 10.0,
                       log_dir: Path | None = None) -> Result:
    """``python -m lapcam_nodes.bag_player`` on one bag, stopped by its id at the limit.

    played: exit 0 with its 'published' line; rejected: a non-zero exit with exactly one
    'error: ' line and no traceback; anything else crashed/unclear; hung past the limit."""
    repo = Path(__file__).resolve().parents[2]
    args = [sys.executable, "-m", "lapcam_nodes.bag_player", "--ros-args", "-p", f"bag:={path}",
            "-p", "ack_timeout:=0.5"]
    t0 = time.monotonic()
    proc = subprocess.Popen(args, env=env, cwd=repo, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
        hung = False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        hung = True
    wall = time.monotonic() - t0
    text = (out or "") + (err or "")
    if log_dir is not None:
        (log_dir / f"player_{Path(path).name}.log").write_text(text)
    errors = [ln for ln in text.splitlines() if ln.startswith("error: ")]
    res = Result(-1, "", "player_process", "crashed", wall_s=round(wall, 3))
    if hung:
        res.outcome, res.message = "hung", f"still running after {timeout_s:.0f} s"
    elif "Traceback" in text:
        res.message = text[text.index("Traceback"):][-600:].replace("\n", " | ")
    elif proc.returncode == 0 and "published " in text:
        res.outcome, res.message = "ok", [ln for ln in text.splitlines() if "published " in ln][-1]
    elif proc.returncode not in (0, None) and len(errors) == 1:
        res.outcome = "rejected" if _one_line_naming(errors[0], path) else "unclear"
        res.message = errors[0]
    else:
        res.message = f"exit {proc.returncode}: " + text[-400:].replace("\n", " | ")
    return res


def _compare_with_load_path(proc: Result, load: Result) -> None:
    """The node must do what its loading path said: publish as many messages as that path
    yielded, or reject the bag too."""
    if proc.outcome == "ok":
        try:
            counts = proc.message.split("published ", 1)[1].split(", ")
            sent = sum(int(c.rsplit("=", 1)[1]) for c in counts if "=" in c)
        except (IndexError, ValueError):
            sent = -1
        proc.messages = sent
        if load.outcome == "rejected" or sent != load.messages:
            proc.outcome = "lost"
            proc.message = (f"published {sent}, the loading path gave {load.messages} "
                            f"({load.outcome}); " + proc.message)[:500]
    elif proc.outcome == "rejected" and load.outcome != "rejected":
        proc.outcome = "unclear"
        proc.message = f"rejected, but the loading path gave {load.outcome}; " + proc.message


# ----------------------------------------------------------------------------- campaign
@dataclass
class Campaign:
    settings: FuzzSettings
    cases: list[Case]
    results: list[Result]
    wall_s: float
    baseline_rss_kb: int

    def to_json(self) -> dict[str, Any]:
        s = asdict(self.settings)
        s["workdir"] = str(s["workdir"]) if s["workdir"] else None
        return {"settings": s, "cases": [asdict(c) for c in self.cases],
                "results": [asdict(r) for r in self.results], "wall_s": self.wall_s,
                "baseline_rss_kb": self.baseline_rss_kb, "summary": summarize(self.results)}


def run_campaign(settings: FuzzSettings,
                 progress: Callable[[int, int], None] | None = None) -> Campaign:
    t0 = time.monotonic()
    tmp = None
    if settings.workdir is None:
        tmp = tempfile.mkdtemp(prefix="lapcam-bagfuzz-")
        work = Path(tmp)
    else:
        work = Path(settings.workdir)
        work.mkdir(parents=True, exist_ok=True)
    try:
        seeds = make_seeds(work)
        cases = make_cases(seeds, settings.n, settings.seed, work / "bags")
        # children fork from here: modules they need are imported once, now
        import rclpy.serialization  # noqa: F401
        import rosbags.typesys  # noqa: F401
        import lapcam_nodes.bag_player  # noqa: F401
        from lapcam_nodes.bag.reader import BagReader  # noqa: F401

        baseline = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        jobs = [(c, t) for c in cases for t in settings.targets]
        results = run_children(jobs, settings, progress)
        if settings.player_sample:
            # half of the sample from bags the loading path rejected, half from the rest,
            # so both the error line and "plays what is readable" are exercised
            rng = random.Random(settings.seed + 1)
            load = {r.index: r for r in results if r.target == "player"}
            rej = [c for c in cases if load[c.index].outcome == "rejected"]
            rest = [c for c in cases if load[c.index].outcome != "rejected"]
            k = min(len(rej), settings.player_sample // 2)
            sample = rng.sample(rej, k) + rng.sample(rest, min(len(rest), settings.player_sample - k))
            from lapcam_nodes.launch import claim_domain_id, ros_env

            env = ros_env(claim_domain_id())   # private, localhost-only, held until this process exits
            for c in sample:
                r = run_player_process(c.path, env, settings.timeout_s)
                r.index, r.kind, r.detail = c.index, c.kind, c.detail
                _compare_with_load_path(r, load[c.index])
                results.append(r)
        return Campaign(settings, cases, results, round(time.monotonic() - t0, 1), baseline)
    finally:
        if tmp is not None and not settings.keep:
            shutil.rmtree(tmp, ignore_errors=True)


def summarize(results: list[Result]) -> dict[str, Any]:
    """{target: {kind: {outcome: n}}}, totals, worst peak RSS."""
    table: dict[str, dict[str, Counter]] = defaultdict(lambda: defaultdict(Counter))
    for r in results:
        table[r.target][r.kind][r.outcome] += 1
    out: dict[str, Any] = {}
    for target, kinds in table.items():
        total = Counter()
        for c in kinds.values():
            total.update(c)
        out[target] = {"kinds": {k: dict(v) for k, v in sorted(kinds.items())},
                       "total": dict(total), "tried": sum(total.values()),
                       "failures": sum(n for o, n in total.items() if o in FAILURES)}
    out["peak_rss_kb"] = max((r.peak_rss_kb for r in results), default=0)
    out["max_wall_s"] = max((r.wall_s for r in results), default=0.0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m offline.bag_fuzz", description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--mem-gib", type=float, default=2.0)
    ap.add_argument("--player-sample", type=int, default=0)
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--json", type=Path, help="write every case and result here")
    a = ap.parse_args(argv)
    st = FuzzSettings(n=a.n, seed=a.seed, timeout_s=a.timeout, workers=a.workers,
                      mem_limit_bytes=int(a.mem_gib * (1 << 30)), player_sample=a.player_sample,
                      workdir=a.workdir, keep=a.workdir is not None)
    camp = run_campaign(st)
    doc = camp.to_json()
    if a.json:
        a.json.write_text(json.dumps(doc, indent=1))
    s = doc["summary"]
    for target in ("reader", "player", "recover", "player_process"):
        if target in s:
            print(f"{target}: {s[target]['tried']} tried, {s[target]['total']}")
    for r in camp.results:
        if r.outcome in FAILURES:
            print(f"FAIL {r.index} {r.kind} {r.target} {r.outcome}: {r.detail} :: {r.message[:300]}")
    return 1 if any(s[t]["failures"] for t in s if isinstance(s[t], dict)) else 0


if __name__ == "__main__":
    sys.exit(main())
