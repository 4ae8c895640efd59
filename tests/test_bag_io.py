"""lapcam_nodes.bag: rosbag2-compatible MCAP writing, tolerant reading, recovery and CLI.

Third-party readers (rosbags AnyReader, mcap + mcap-ros2-support) must decode every
field of what we wrote; a bag from rosbags' writer must read through BagReader; cut
files must give exactly the messages of their complete chunks.
"""

from __future__ import annotations

import array
import dataclasses
import hashlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from lapcam_nodes.bag import (
    BagCorruptError,
    BagEmptyError,
    BagError,
    BagExistsError,
    BagReader,
    BagTruncatedError,
    BagWriter,
    SchemaNotFoundError,
    recover,
)
from lapcam_nodes.bag.schema import find_interface_file, schema_text
from lapcam_nodes.bag.writer import normalize_qos, qos_from_rclpy, qos_to_yaml

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_712_345_678_000_000_000  # ns since epoch


# ----------------------------------------------------------------------------- helpers
def plain(obj):
    """Any decoded message (rclpy, rosbags dataclass, mcap-ros2 dynamic) -> plain data."""
    if hasattr(obj, "get_fields_and_field_types"):
        return {k: plain(getattr(obj, k)) for k in obj.get_fields_and_field_types()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.name != "__msgtype__" and not f.name.isupper()}  # skip constants
    if hasattr(obj, "_type") and hasattr(type(obj), "__slots__"):
        return {k: plain(getattr(obj, k)) for k in type(obj).__slots__}
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return list(bytes(obj))
    if isinstance(obj, (np.ndarray, np.generic, array.array)):
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [plain(x) for x in obj]
    return obj


def make_messages():
    """(topic, type, message, log time) for every type the task names."""
    from builtin_interfaces.msg import Time
    from lapcam_msgs.msg import DirectionCommand
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Header, String

    rng = np.random.default_rng(7)
    out = []
    for i in range(3):
        img = Image()
        img.header = Header(stamp=Time(sec=1712345678 + i, nanosec=1000 * i), frame_id="camera_optical")
        img.height, img.width, img.encoding, img.is_bigendian, img.step = 480, 640, "rgb8", 0, 640 * 3
        img.data = rng.integers(0, 256, 640 * 480 * 3, dtype=np.uint8).tobytes()
        out.append(("/camera/image_raw", "sensor_msgs/msg/Image", img, T0 + i * 33_000_000))
    for i in range(5):
        js = JointState()
        js.header = Header(stamp=Time(sec=5, nanosec=i), frame_id="")
        js.name = [f"joint{k}" for k in range(1, 8)]
        js.position = [float(x) for x in rng.normal(size=7)]
        js.velocity = [0.1 * k - 0.3 for k in range(7)]
        js.effort = []
        out.append(("/joint_states", "sensor_msgs/msg/JointState", js, T0 + 1_000 + i * 10_000_000))
    for i, text in enumerate(["", "hello", "ünïcødé ✓", "x" * 5000]):
        out.append(("/voice/text", "std_msgs/msg/String", String(data=text), T0 + 2_000 + i * 5_000_000))
    for i in range(4):
        d = DirectionCommand()
        d.header = Header(stamp=Time(sec=7, nanosec=123 + i), frame_id="img")
        d.du, d.dv, d.dz, d.has_roll, d.droll = -1, 1, 0, bool(i % 2), -1 if i % 2 else 0
        d.strategy_id, d.strategy_name = 255 - i, f"strategy {i}"
        d.prob_u = [0.25, 0.5, 0.25]
        d.prob_v = [0.125, 0.75, 0.125]
        d.prob_z = [0.0, 1.0, 0.0]
        d.source, d.ttl = DirectionCommand.SOURCE_VOICE, 0.5
        out.append(("/lapcam/direction", "lapcam_msgs/msg/DirectionCommand", d, T0 + 3_000 + i * 7_000_000))
    out.sort(key=lambda x: x[3])
    return out


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.serialization import serialize_message

    msgs = make_messages()
    bag = tmp_path_factory.mktemp("bags") / "demo"
    qos = {"/camera/image_raw": [qos_from_rclpy(qos_profile_sensor_data)]}
    with BagWriter(bag, chunk_size=256 * 1024) as w:
        for topic, typ, _, _ in msgs:
            w.add_topic(topic, typ, qos.get(topic))
        for topic, _, m, t in msgs:
            w.write(topic, serialize_message(m), t, publish_time_ns=t - 5)
    return bag, msgs


# ----------------------------------------------------------------------------- schema
def test_schema_text_is_rosbag2_layout():
    def raw(t):
        return find_interface_file(t).read_text()

    want = (raw("sensor_msgs/msg/Image")
            + "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" + raw("std_msgs/msg/Header")
            + "\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n" + raw("builtin_interfaces/msg/Time"))
    assert schema_text("sensor_msgs/msg/Image") == want
    from rosbags.typesys import get_types_from_msg

    parts = get_types_from_msg(schema_text("lapcam_msgs/msg/DirectionCommand"), "lapcam_msgs/msg/DirectionCommand")
    assert list(parts) == ["lapcam_msgs/msg/DirectionCommand", "std_msgs/msg/Header",
                           "builtin_interfaces/msg/Time"]
    # depth-first, each once: Pose/Point/Quaternion before Header, Time once
    names = [ln[5:] for ln in schema_text("geometry_msgs/msg/PoseWithCovarianceStamped").splitlines()
             if ln.startswith("MSG: ")]
    assert names == ["geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
                     "geometry_msgs/Quaternion", "std_msgs/Header", "builtin_interfaces/Time"]
    with pytest.raises(SchemaNotFoundError):
        schema_text("fake_pkg/msg/Thing")


# ----------------------------------------------------------------------------- layout + readers
def test_layout_matches_rosbag2(written):
    from mcap.reader import make_reader

    bag, msgs = written
    files = sorted(p.name for p in bag.iterdir())
    assert files == ["demo_0.mcap", "metadata.yaml"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == len(msgs)
    assert meta["relative_file_paths"] == ["demo_0.mcap"]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == msgs[0][3]
    assert meta["duration"]["nanoseconds"] == msgs[-1][3] - msgs[0][3]
    assert meta["files"][0]["message_count"] == len(msgs)
    assert meta["compression_format"] == "" and meta["compression_mode"] == ""
    assert meta["custom_data"] is None
    by_topic = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    img = by_topic["/camera/image_raw"]
    assert img["message_count"] == 3
    assert img["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert img["topic_metadata"]["type_description_hash"].startswith("RIHS01_")

    with (bag / "demo_0.mcap").open("rb") as f:
        r = make_reader(f, validate_crcs=True)
        hdr = r.get_header()
        assert hdr.profile == "ros2" and hdr.library.startswith("lapcam-bag/")
        summ = r.get_summary()
        assert {s.name for s in summ.schemas.values()} == {t for _, t, _, _ in msgs}
        assert all(s.encoding == "ros2msg" for s in summ.schemas.values())
        for ch in summ.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            topic_meta = by_topic[ch.topic]["topic_metadata"]
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"]) == topic_meta["offered_qos_profiles"]
            assert ch.metadata["topic_type_hash"] == topic_meta["type_description_hash"]
        assert summ.statistics.message_count == len(msgs)
        md = list(r.iter_metadata())
        assert [m.name for m in md] == ["rosbag2"]
        inner = yaml.safe_load(md[0].metadata["serialized_metadata"])
        assert inner["version"] == 9 and inner["message_count"] == len(msgs)
        n = sum(1 for _ in r.iter_messages())  # CRCs validated
        assert n == len(msgs)


def test_rosbags_anyreader_decodes_every_field(written):
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosReliability
    from rosbags.typesys import Stores, get_typestore

    bag, msgs = written
    for path in (bag, bag / "demo_0.mcap"):
        # lapcam types are not in the jazzy store: AnyReader must use the embedded schemas
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as ar:
            got = [(c.topic, c.msgtype, t, ar.deserialize(raw, c.msgtype)) for c, t, raw in ar.messages()]
            if path == bag:  # rosbags takes the type hash from metadata.yaml
                conns = {c.topic: c for c in ar.connections}
        assert len(got) == len(msgs)
        for (topic, typ, m, t), (gtopic, gtyp, gt, gm) in zip(msgs, got):
            assert (gtopic, gtyp, gt) == (topic, typ, t)
            assert plain(gm) == plain(m), topic
    assert conns["/camera/image_raw"].ext.offered_qos_profiles[0].reliability == QosReliability.BEST_EFFORT
    assert conns["/lapcam/direction"].digest.startswith("RIHS01_")
    cmd = next(g for g in got if g[1] == "lapcam_msgs/msg/DirectionCommand")
    assert cmd[3].SOURCE_VOICE == "voice"


def test_mcap_ros2_decoder_decodes_every_field(written):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, msgs = written
    with (bag / "demo_0.mcap").open("rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [(ch.topic, sc.name, m.log_time, m.publish_time, dec)
               for sc, ch, m, dec in r.iter_decoded_messages(log_time_order=True)]
    assert len(got) == len(msgs)
    for (topic, typ, m, t), (gtopic, gtyp, gt, gpub, gm) in zip(msgs, got):
        assert (gtopic, gtyp, gt, gpub) == (topic, typ, t, t - 5)
        assert plain(gm) == plain(m), topic


def test_bagreader_roundtrip_and_filters(written):
    from lapcam_msgs.msg import DirectionCommand
    from sensor_msgs.msg import Image

    bag, msgs = written
    r = BagReader(bag)
    assert r.complete and r.message_count == len(msgs)
    assert r.topics() == {t: ty for t, ty, _, _ in msgs}
    assert r.topic_info()["/joint_states"].count == 5
    assert r.time_range() == (msgs[0][3], msgs[-1][3])
    got = list(r.decoded())
    for (topic, typ, m, t), (gtopic, gtyp, gt, gm) in zip(msgs, got, strict=True):
        assert (gtopic, gtyp, gt) == (topic, typ, t)
        assert type(gm) is type(m) and gm == m
    assert isinstance(got[0][3], Image)
    dyn = list(r.decoded(topics=["/lapcam/direction"], dynamic=True))
    assert len(dyn) == 4 and not isinstance(dyn[0][3], DirectionCommand)
    assert [plain(x[3]) for x in dyn] == [plain(m) for tp, _, m, _ in msgs if tp == "/lapcam/direction"]
    # filters: start inclusive, end exclusive, topic subset
    t_lo, t_hi = msgs[3][3], msgs[10][3]
    sel = list(r.messages(start_ns=t_lo, end_ns=t_hi))
    assert [x[2] for x in sel] == [t for _, _, _, t in msgs if t_lo <= t < t_hi]
    only = list(r.messages(topics=["/voice/text"]))
    assert len(only) == 4 and {x[0] for x in only} == {"/voice/text"}
    assert list(r.messages(topics=[])) == []
    assert r.last_report.ok


def test_reads_bag_from_rosbags_writer(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    String = ts.types["std_msgs/msg/String"]
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    path = tmp_path / "from_rosbags"
    sent = []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c1 = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        c2 = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for i in range(10):
            s = String(data=f"msg {i}")
            w.write(c1, T0 + 2 * i, ts.serialize_cdr(s, "std_msgs/msg/String"))
            j = JointState(header=Header(stamp=Time(sec=i, nanosec=0), frame_id="base"),
                           name=["a", "b"], position=np.array([i, -i], dtype=np.float64),
                           velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
            w.write(c2, T0 + 2 * i + 1, ts.serialize_cdr(j, "sensor_msgs/msg/JointState"))
            sent += [("/chatter", s), ("/joint_states", j)]
    r = BagReader(path)
    assert r.topics() == {"/chatter": "std_msgs/msg/String", "/joint_states": "sensor_msgs/msg/JointState"}
    got = list(r.decoded())
    assert len(got) == 20 and r.complete and r.last_report.ok
    for (topic, m), (gtopic, _, _, gm) in zip(sent, got):
        assert gtopic == topic and plain(gm) == plain(m)
    assert [plain(x[3]) for x in r.decoded(dynamic=True)] == [plain(m) for _, m in sent]


# ----------------------------------------------------------------------------- unknown type
FAKE_SCHEMA = """\
# A made-up type that no installed package defines.
uint8 KIND_A=1
string NAME_DEFAULT="thing"
string name
float64[] values
int32[2] pair
uint8[] blob
fake_pkg/Inner inner
fake_pkg/Inner[] inners
builtin_interfaces/Time stamp
================================================================================
MSG: fake_pkg/Inner
bool flag
uint16 count
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def test_unknown_type_decodes_from_embedded_schema(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.EMPTY)
    ts.register(get_types_from_msg(FAKE_SCHEMA, "fake_pkg/msg/Thing"))
    Thing, Inner, Time = (ts.types[n] for n in ("fake_pkg/msg/Thing", "fake_pkg/msg/Inner",
                                                "builtin_interfaces/msg/Time"))
    objs = [Thing(name=f"t{i}", values=np.array([0.5 * i, -1.0]), pair=np.array([i, -i], dtype=np.int32),
                  blob=np.frombuffer(bytes(range(i * 3)), dtype=np.uint8),
                  inner=Inner(flag=bool(i % 2), count=i),
                  inners=[Inner(flag=True, count=k) for k in range(i)],
                  stamp=Time(sec=i, nanosec=7)) for i in range(4)]
    bag = tmp_path / "fake"
    with BagWriter(bag) as w:
        with pytest.raises(SchemaNotFoundError):
            w.add_topic("/thing", "fake_pkg/msg/Thing")
        w.add_topic("/thing", "fake_pkg/msg/Thing", schema_text=FAKE_SCHEMA,
                    type_hash=ts.hash_rihs01("fake_pkg/msg/Thing"))
        for i, o in enumerate(objs):
            w.write("/thing", ts.serialize_cdr(o, "fake_pkg/msg/Thing"), T0 + i)
    r = BagReader(bag)
    assert r.topics() == {"/thing": "fake_pkg/msg/Thing"}
    got = list(r.decoded())
    assert len(got) == 4
    for o, (_, typ, _, g) in zip(objs, got):
        assert typ == "fake_pkg/msg/Thing"
        assert plain(g) == plain(o)
    # and a third-party reader agrees (hash check included)
    with AnyReader([bag]) as ar:
        back = [plain(ar.deserialize(raw, c.msgtype)) for c, _, raw in ar.messages()]
    assert back == [plain(o) for o in objs]
    # the CLI prints it too
    res = _cli("cat", str(bag), "--topic", "/thing", "-n", "2")
    assert res.returncode == 0 and res.stdout.count("--- # /thing") == 2 and "name: t1" in res.stdout


# ----------------------------------------------------------------------------- truncation / recovery
def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lapcam_nodes.bag.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=60)


@pytest.fixture(scope="module")
def chunked(tmp_path_factory):
    """Many small chunks: (bag, [(topic, t, data)], [(chunk end, {t}, chunk start)], provisional yaml)."""
    from mcap.reader import make_reader
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    bag = tmp_path_factory.mktemp("chunked") / "rec"
    sent = []
    with BagWriter(bag, chunk_size=2048, flush_interval_s=None) as w:
        w.add_topic("/s", "std_msgs/msg/String")
        w.add_topic("/js", "sensor_msgs/msg/JointState")
        provisional = (bag / "metadata.yaml").read_text()
        for i in range(300):
            if i % 3:
                data = serialize_message(String(data=f"message {i} " + "z" * (i % 50)))
                topic = "/s"
            else:
                data = serialize_message(JointState(name=["j1", "j2"], position=[i * 0.5, -1.0]))
                topic = "/js"
            w.write(topic, data, T0 + i * 1_000_000)
            sent.append((topic, T0 + i * 1_000_000, data))
    with (bag / "rec_0.mcap").open("rb") as f:
        summ = make_reader(f).get_summary()
        # what was stored (the writer trims rclpy's stray tail bytes), read independently
        stored = [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages()]
    assert [(tp, t) for tp, t, _ in stored] == [(tp, t) for tp, t, _ in sent]
    assert all(d == s[2][:len(d)] for (_, _, d), s in zip(stored, sent))
    sent = stored
    chunks = [(ci.chunk_start_offset + ci.chunk_length,
               {t for _, t, _ in sent if ci.message_start_time <= t <= ci.message_end_time},
               ci.chunk_start_offset)
              for ci in sorted(summ.chunk_indexes, key=lambda c: c.chunk_start_offset)]
    assert len(chunks) > 10 and sum(len(c[1]) for c in chunks) == len(sent)
    return bag, sent, chunks, provisional


def _cut_copy(src_bag: Path, dst: Path, nbytes: int, provisional: str) -> Path:
    dst.mkdir()
    data = (src_bag / "rec_0.mcap").read_bytes()[:nbytes]
    (dst / "rec_0.mcap").write_bytes(data)
    (dst / "metadata.yaml").write_text(provisional)
    return dst


def test_truncated_bags_recover_all_complete_chunks(chunked, tmp_path):
    from rosbags.highlevel import AnyReader

    bag, sent, chunks, provisional = chunked
    size = (bag / "rec_0.mcap").stat().st_size
    ends = [c[0] for c in chunks]
    raw = (bag / "rec_0.mcap").read_bytes()
    hdr_end = 8 + 9 + int.from_bytes(raw[9:17], "little")
    cuts = [hdr_end, hdr_end + 5, ends[0] - 1, ends[0], ends[0] + 5, (ends[3] + ends[4]) // 2, ends[-1] - 10,
            ends[-1] + 3, size - 40, size - 1]
    for k, cut in enumerate(cuts):
        broken = _cut_copy(bag, tmp_path / f"broken{k}", cut, provisional)
        before = _sha(broken / "rec_0.mcap")
        expect = sorted(t for end, ts, _ in chunks if end <= cut for t in ts)
        r = BagReader(broken)
        assert not r.complete
        got = [t for _, _, t, _ in r.messages()]
        assert got == expect, f"cut at {cut}"
        assert r.last_report.truncated
        # strict mode: the same messages, then BagTruncatedError
        seen = []
        with pytest.raises(BagTruncatedError) as ei:
            for m in r.messages(tolerate_truncation=False):
                seen.append(m[2])
        assert seen == expect and ei.value.recovered == len(expect)
        out = tmp_path / f"fixed{k}"
        rep = recover(broken, out)
        assert rep.messages == len(expect) and rep.truncated
        assert _sha(broken / "rec_0.mcap") == before  # input never modified
        fixed = BagReader(out)
        assert fixed.complete and fixed.message_count == len(expect)
        both = {"/s": "std_msgs/msg/String", "/js": "sensor_msgs/msg/JointState"}
        if cut >= chunks[0][2]:  # topic records are written before the first chunk
            assert fixed.topics() == both
        else:
            assert fixed.topics().items() <= both.items()
        want = {t: (topic, data) for topic, t, data in sent}
        assert [(tp, t, d) for tp, _, t, d in fixed.messages()] == [
            (want[t][0], t, want[t][1]) for t in expect]
        meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["message_count"] == len(expect) and meta["custom_data"] is None
        with AnyReader([out]) as ar:
            assert sum(1 for _ in ar.messages()) == len(expect)
    # a cut inside the very first header record is an (empty-file) error, in one line
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes((bag / "rec_0.mcap").read_bytes()[:12])
    with pytest.raises(BagEmptyError):
        BagReader(tiny)
    res = _cli("recover", str(tiny), str(tmp_path / "never"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stderr.startswith("error: ")
    assert not (tmp_path / "never").exists()


def test_cli_on_truncated_bag(chunked, tmp_path):
    bag, sent, chunks, provisional = chunked
    cut = (chunks[5][0] + chunks[6][0]) // 2
    broken = _cut_copy(bag, tmp_path / "b", cut, provisional)
    n = sum(len(ts) for end, ts, _ in chunks if end <= cut)
    res = _cli("info", str(broken))
    assert res.returncode == 0, res.stderr
    assert f"Messages:          {n}" in res.stdout and "warning:" in res.stdout and "recover" in res.stdout
    res = _cli("recover", str(broken), str(tmp_path / "out"))
    assert res.returncode == 0 and f"recovered {n} messages" in res.stdout
    res = _cli("info", str(tmp_path / "out"))
    assert res.returncode == 0 and "closed properly" in res.stdout and "warning" not in res.stdout
    res = _cli("recover", str(broken), str(tmp_path / "out"))  # exists: refuse
    assert res.returncode == 2 and res.stderr.strip().startswith("error: ") and "exists" in res.stderr
    res = _cli("cat", str(broken), "--topic", "/js", "-n", "3")
    assert res.returncode == 0 and res.stdout.count("--- # /js") == 3 and "position:" in res.stdout


def test_damaged_chunk_is_skipped(chunked, tmp_path):
    bag, sent, chunks, _ = chunked
    data = bytearray((bag / "rec_0.mcap").read_bytes())
    end, lost, start = chunks[3]
    # flip bytes in the middle of chunk 4's compressed payload (zstd or the CRC must catch it)
    mid = (start + 60 + end) // 2
    for k in range(mid, mid + 8):
        data[k] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = BagReader(bad)
    got = [t for _, _, t, _ in r.messages()]
    assert start + 60 < mid < end - 8
    assert got == sorted(t for _, t, _ in sent if t not in lost)
    assert r.last_report.corrupt_chunks == 1 and not r.last_report.truncated
    with pytest.raises(BagCorruptError):
        list(r.messages(tolerate_truncation=False))


def test_hard_kill_loses_only_the_open_chunk(tmp_path):
    """A real SIGKILL of a writing process: everything flushed before survives."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    payload = serialize_message(String(data="tick")).hex()
    bag = tmp_path / "killed"
    child = f"""
import sys, time
from lapcam_nodes.bag import BagWriter
w = BagWriter({str(bag)!r}, flush_interval_s=None)
w.add_topic("/tick", "std_msgs/msg/String")
data = bytes.fromhex({payload!r})
for i in range(100):
    w.write("/tick", data, {T0} + i)
w.flush()                       # 100 messages in complete chunks
for i in range(100, 130):
    w.write("/tick", data, {T0} + i)   # open chunk, never flushed
print("ready", flush=True)
time.sleep(60)
"""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"] == {"lapcam.provisional": "true"}  # never closed
    assert meta["topics_with_message_count"][0]["topic_metadata"]["name"] == "/tick"
    r = BagReader(bag)
    assert not r.complete and [t - T0 for _, _, t, _ in r.messages()] == list(range(100))
    rep = recover(bag, tmp_path / "fixed")
    assert rep.messages == 100 and BagReader(tmp_path / "fixed").complete


def test_time_based_flush_makes_one_chunk_per_message(tmp_path):
    from mcap.reader import make_reader

    with BagWriter(tmp_path / "t", flush_interval_s=0.0) as w:
        w.add_topic("/s", "std_msgs/msg/String")
        for i in range(6):
            w.write("/s", b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", T0 + i)
    with (tmp_path / "t" / "t_0.mcap").open("rb") as f:
        st = make_reader(f).get_summary().statistics
    assert st.message_count == 6 and st.chunk_count == 6


# ----------------------------------------------------------------------------- errors, empty, overwrite
def test_cli_corrupt_and_missing_files_print_one_error_line(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(os.urandom(4096))
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for args in (("info", str(junk)), ("cat", str(junk)), ("info", str(empty)),
                 ("info", str(tmp_path / "nope")), ("recover", str(junk), str(tmp_path / "o"))):
        res = _cli(*args)
        assert res.returncode == 2, args
        assert res.stderr.startswith("error: ") and res.stderr.count("\n") == 1, res.stderr
        assert "Traceback" not in res.stderr and res.stdout == ""
    assert not (tmp_path / "o").exists()
    with pytest.raises(BagCorruptError):
        BagReader(junk)
    with pytest.raises(BagEmptyError):
        BagReader(empty)
    d = tmp_path / "dir_without_mcap"
    d.mkdir()
    with pytest.raises(BagError):
        BagReader(d)


def test_empty_bags(tmp_path):
    from rosbags.highlevel import AnyReader

    with BagWriter(tmp_path / "no_topics"):
        pass
    with BagWriter(tmp_path / "no_msgs") as w:
        w.add_topic("/s", "std_msgs/msg/String")
    r = BagReader(tmp_path / "no_topics")
    assert r.topics() == {} and list(r.messages()) == [] and r.duration_ns == 0
    r = BagReader(tmp_path / "no_msgs")
    assert r.topics() == {"/s": "std_msgs/msg/String"} and r.message_count == 0
    assert r.time_range() == (None, None) and r.complete
    with AnyReader([tmp_path / "no_msgs"]) as ar:
        assert [c.topic for c in ar.connections] == ["/s"] and list(ar.messages()) == []
    res = _cli("info", str(tmp_path / "no_msgs"))
    assert res.returncode == 0 and "Messages:          0" in res.stdout and "Count: 0" in res.stdout
    rep = recover(tmp_path / "no_msgs", tmp_path / "no_msgs_copy")
    assert rep.messages == 0
    assert BagReader(tmp_path / "no_msgs_copy").topics() == {"/s": "std_msgs/msg/String"}


def test_never_overwrites(tmp_path, written):
    bag, _ = written
    before = {p.name: _sha(p) for p in bag.iterdir()}
    with pytest.raises(BagExistsError):
        BagWriter(bag)
    with pytest.raises(BagExistsError):
        recover(tmp_path / "whatever", bag)
    f = tmp_path / "a_file"
    f.write_text("keep me")
    with pytest.raises(BagExistsError):
        BagWriter(f)
    assert f.read_text() == "keep me"
    assert {p.name: _sha(p) for p in bag.iterdir()} == before
    w = BagWriter(tmp_path / "new")
    w.close()
    w.close()  # idempotent
    with pytest.raises(BagError):
        w.write("/x", b"", 0)


def test_writer_api_errors_and_qos(tmp_path):
    from rclpy.qos import QoSProfile, qos_profile_sensor_data

    with BagWriter(tmp_path / "q") as w:
        with pytest.raises(BagError):
            w.write("/unknown", b"", 0)
        # rosbag2 v8 style ints are normalised to v9 names
        v8 = ("- history: 1\n  depth: 5\n  reliability: 2\n  durability: 2\n"
              "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n"
              "  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false\n")
        w.add_topic("/a", "std_msgs/msg/String", v8)
        w.add_topic("/a", "std_msgs/msg/String")  # same type again: fine
        with pytest.raises(BagError):
            w.add_topic("/a", "std_msgs/msg/Int32")
        w.add_topic("/b", "std_msgs/String", [QoSProfile(depth=3), qos_profile_sensor_data])
    r = BagReader(tmp_path / "q")
    ti = r.topic_info()
    a = yaml.safe_load(ti["/a"].offered_qos_profiles)
    assert a[0]["history"] == "keep_last" and a[0]["reliability"] == "best_effort" and a[0]["depth"] == 5
    b = yaml.safe_load(ti["/b"].offered_qos_profiles)
    assert [p["reliability"] for p in b] == ["reliable", "best_effort"]
    assert ti["/b"].type == "std_msgs/msg/String"
    assert qos_to_yaml(normalize_qos(ti["/a"].offered_qos_profiles)) == ti["/a"].offered_qos_profiles


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_chunk_compressions(tmp_path, compression):
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from std_msgs.msg import String

    with BagWriter(tmp_path / "c", compression=compression, chunk_size=64) as w:
        w.add_topic("/s", "std_msgs/msg/String")
        for i in range(20):
            w.write("/s", serialize_message(String(data=f"m{i}")), T0 + i)
    assert [m.data for *_, m in BagReader(tmp_path / "c").decoded()] == [f"m{i}" for i in range(20)]
    with AnyReader([tmp_path / "c"]) as ar:
        assert [ar.deserialize(raw, c.msgtype).data for c, _, raw in ar.messages()] == [
            f"m{i}" for i in range(20)]


def test_rclpy_tail_bytes_trimmed_but_long_surplus_kept(tmp_path):
    """serialize_message here pads JointState with 8 stray bytes that rosbags rejects."""
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    raw = serialize_message(JointState(name=["j1"], position=[1.0]))
    with BagWriter(tmp_path / "trim") as w:
        w.add_topic("/js", "sensor_msgs/msg/JointState")
        w.write("/js", raw, T0)
        w.write("/js", raw + bytes(100), T0 + 1)  # not a stray tail: left alone
    (_, _, _, a), (_, _, _, b) = BagReader(tmp_path / "trim").messages()
    assert len(a) <= len(raw) and raw.startswith(a) and b == raw + bytes(100)
    js = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(a, "sensor_msgs/msg/JointState")
    assert list(js.name) == ["j1"] and js.position.tolist() == [1.0]
