"""Recording and replaying over real DDS, with real processes.

(a) bag_recorder records what the test publishes (640x480 images, 100 Hz joint
states, a lapcam_msgs type, strings, a latched flag) and rosbags' AnyReader and
mcap-ros2-support decode every field of it; (b) SIGTERM closes the bag, SIGKILL
leaves it readable up to the last complete chunk and ``lapcam_nodes.bag.cli recover``
rebuilds it; (c) bag_player (through scripts/replay.sh) republishes a bag written
by rosbags and one of ours byte for byte, with /clock, rate, start offset, topic
filter and remapping; (d) a recorded sim run replayed through tool_tracker and the
controller on sim time reproduces the recorded commands.

Every wait is for a state (matched endpoints, messages on disk or received, a process
exit), never a fixed sleep.
"""
from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from dds_utils import REPO, NodeProcess, wait_until
from test_bag_io import make_messages, plain

pytestmark = [pytest.mark.dds, pytest.mark.timeout(120)]

T0 = 1_712_345_678_000_000_000


# ----------------------------------------------------------------------------- helpers
def as_bytes(x) -> bytes:
    if isinstance(x, (bytes, bytearray, memoryview)):
        return bytes(x)
    try:
        return np.frombuffer(x, dtype=np.uint8).tobytes()
    except (TypeError, ValueError):
        return np.asarray(x, dtype=np.uint8).tobytes()


def same_cdr(received: list[bytes], recorded: list[bytes]) -> bool:
    """Byte-identical, except that DDS may pad a payload to a multiple of 4 bytes with
    zeros (a CDR reader ignores them; rosbags' writer does not pad)."""
    if len(received) != len(recorded):
        return False
    for a, b in zip(received, recorded):
        if a != b and not (a.startswith(b) and len(a) - len(b) < 4 and not a[len(b):].strip(b"\0")):
            return False
    return True


def content(msg):
    """Comparable form of a decoded message (any decoder); image bytes kept as bytes
    (a 921 600-element list per frame would make the comparison crawl)."""
    if hasattr(msg, "encoding") and hasattr(msg, "step") and hasattr(msg, "data"):
        return (plain(msg.header), msg.height, msg.width, msg.encoding, msg.is_bigendian, msg.step,
                as_bytes(msg.data))
    return plain(msg)


def logtext(proc: NodeProcess) -> str:
    """A process's log, also after stop() (which closes the handle)."""
    return proc.log_path.read_text(errors="replace")


def until(node, ex, pred, timeout: float, what: str, proc: NodeProcess | None = None) -> None:
    """wait_until, with the tail of the process's log (read at failure) in the message."""
    try:
        wait_until(node, ex, pred, timeout, what)
    except AssertionError as e:
        raise AssertionError(f"{e}\n--- {proc.name} log:\n{logtext(proc)[-2000:]}" if proc else str(e)) from None


def recorder(tmp_path: Path, out: Path, topics: list[str], name="recorder", extra=()) -> NodeProcess:
    tl = "[" + ", ".join(f"'{t}'" for t in topics) + "]"
    return NodeProcess.module("lapcam_nodes.bag_recorder", ["-p", f"output:={out}", "-p", f"topics:={tl}", *extra],
                              dict(os.environ), tmp_path, name)


def readable_count(bag: Path) -> int:
    """Messages readable from a bag that may still be open (complete chunks only)."""
    from lapcam_nodes.bag import BagError, BagReader

    try:
        return BagReader(bag).check(verify=True).messages
    except (BagError, OSError):
        return 0


def wait_on_disk(node, ex, bag: Path, n: int, timeout: float, proc: NodeProcess) -> None:
    last = [0.0]

    def ok():
        if time.monotonic() - last[0] < 0.3:  # a scan decompresses the whole bag
            return False
        last[0] = time.monotonic()
        return readable_count(bag) >= n

    until(node, ex, ok, timeout, f"{n} messages on disk in {bag}", proc)


def wait_matched(node, ex, pubs, proc: NodeProcess, timeout=30.0) -> None:
    until(node, ex, lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout,
          f"{proc.name} subscribed to {[p.topic_name for p in pubs]}", proc)


def pace(ex, t_wall: float) -> None:
    """Keep the executor serving until monotonic time t_wall (a publisher's rate)."""
    while True:
        dt = t_wall - time.monotonic()
        if dt <= 0:
            return
        ex.spin_once(timeout_sec=min(dt, 0.005))


def complete_chunk_messages(mcap_file: Path) -> int:
    """Independent of lapcam_nodes.bag: messages inside the chunk records that are whole
    in a (possibly cut) MCAP file, using mcap's own record parsers."""
    import io

    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk

    data = mcap_file.read_bytes()
    pos, n = 8, 0
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > len(data):
            break
        if op == 0x06:
            ch = Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9:pos + 9 + length])))
            raw = (zstandard.ZstdDecompressor().decompress(ch.data, max_output_size=ch.uncompressed_size)
                   if ch.compression == "zstd" else ch.data)
            p = 0
            while p + 9 <= len(raw):
                iop, ilen = struct.unpack_from("<BQ", raw, p)
                n += iop == 0x05
                p += 9 + ilen
        pos += 9 + length
    return n


def anyreader_messages(bag: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as ar:
        return [(c.topic, t, ar.deserialize(raw, c.msgtype)) for c, t, raw in ar.messages()]


def mcap_ros2_messages(mcap_file: Path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap_file.open("rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(ch.topic, m.log_time, m.publish_time, dec)
                for _, ch, m, dec in r.iter_decoded_messages(log_time_order=False)]


def recorder_stats(bag: Path) -> dict:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return json.loads(meta["custom_data"]["lapcam.recorder"])


@pytest.fixture
def node(ros_context):
    from rclpy.node import Node

    ctx, ex = ros_context
    n = Node("bag_test", context=ctx)
    ex.add_node(n)
    yield n, ex
    n.destroy_node()


@pytest.fixture
def procs():
    """Processes a test starts; all stopped (by process group) at the end."""
    started: list[NodeProcess] = []
    yield started
    for p in started:
        if p.alive():
            p.stop()


# ----------------------------------------------------------------------------- (a) recording
def test_recorder_records_dds_topics_field_by_field(node, procs, tmp_path):
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Bool, Header, String

    from lapcam_msgs.msg import DirectionCommand
    from lapcam_nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

    n, ex = node
    pubs = {"/camera/image_raw": n.create_publisher(Image, "/camera/image_raw", SENSOR_QOS),
            "/joint_states": n.create_publisher(JointState, "/joint_states", SENSOR_QOS),
            "/lapcam/direction": n.create_publisher(DirectionCommand, "/lapcam/direction", RELIABLE_QOS),
            "/lapcam/voice/text": n.create_publisher(String, "/lapcam/voice/text", RELIABLE_QOS),
            "/lapcam/estop": n.create_publisher(Bool, "/lapcam/estop", LATCHED_QOS)}
    sent: dict[str, list] = {t: [] for t in pubs}
    # latched: published before the recorder exists, must still be recorded
    pubs["/lapcam/estop"].publish(Bool(data=True))
    sent["/lapcam/estop"].append(Bool(data=True))
    bag = tmp_path / "rec"
    rec = recorder(tmp_path, bag, list(pubs))
    procs.append(rec)
    wait_matched(n, ex, pubs.values(), rec)

    rng = np.random.default_rng(3)
    wall = [time.time_ns()]
    t_start = time.monotonic()
    for k in range(200):  # 2 s: joint states at 100 Hz, images at 30 Hz, the rest slower
        pace(ex, t_start + 0.01 * k)
        stamp = Time(sec=100 + k // 100, nanosec=(k % 100) * 10_000_000)
        js = JointState(header=Header(stamp=stamp, frame_id="base"), name=[f"joint{i}" for i in range(1, 8)],
                        position=rng.normal(size=7).tolist(), velocity=rng.normal(size=7).tolist(), effort=[])
        pubs["/joint_states"].publish(js)
        sent["/joint_states"].append(js)
        if k % 10 in (0, 3, 6):  # 30 Hz
            img = Image(header=Header(stamp=stamp, frame_id="camera_optical"), height=480, width=640,
                        encoding="rgb8", is_bigendian=0, step=640 * 3)
            img.data = rng.integers(0, 256, 640 * 480 * 3, dtype=np.uint8).tobytes()
            pubs["/camera/image_raw"].publish(img)
            sent["/camera/image_raw"].append(img)
        if k % 20 == 5:
            d = DirectionCommand(header=Header(stamp=stamp, frame_id="img"), du=-1, dv=1, dz=k % 3 - 1,
                                 has_roll=bool(k % 40), droll=1, strategy_id=k, strategy_name=f"s{k}",
                                 prob_u=[0.25, 0.5, 0.25], prob_v=[0.0, 0.0, 1.0], prob_z=[0.1, 0.8, 0.1],
                                 source=DirectionCommand.SOURCE_VOICE, ttl=0.5)
            pubs["/lapcam/direction"].publish(d)
            sent["/lapcam/direction"].append(d)
        if k % 25 == 7:
            s = String(data=["", "zoom in", "ünïcødé ✓", "x" * 3000][(k // 25) % 4])
            pubs["/lapcam/voice/text"].publish(s)
            sent["/lapcam/voice/text"].append(s)
    wall.append(time.time_ns())
    total = sum(len(v) for v in sent.values())
    wait_on_disk(n, ex, bag, total, 30, rec)
    assert rec.stop(signal.SIGINT) == 0, logtext(rec)[-2000:]
    log = logtext(rec)
    assert "closed bag" in log and "Traceback" not in log

    stats = recorder_stats(bag)
    for topic, msgs in sent.items():
        st = stats["topics"][topic]
        assert st["recorded"] == len(msgs), (topic, st)
        assert st["dropped"] == 0 and st["lost_events"] == 0, (topic, st)
    for topic in ("/camera/image_raw", "/joint_states", "/lapcam/direction", "/lapcam/voice/text"):
        st = stats["topics"][topic]
        assert st["published"] == len(sent[topic]) and st["before_subscribed"] == 0, (topic, st)

    # rosbags' AnyReader, bag folder (type hashes, QoS from metadata.yaml)
    got = anyreader_messages(bag)
    assert len(got) == total
    for topic, msgs in sent.items():
        mine = [(t, m) for tp, t, m in got if tp == topic]
        assert [content(m) for _, m in mine] == [content(m) for m in msgs], topic
        times = [t for t, _ in mine]
        assert times == sorted(times) and wall[0] - 2_000_000_000 <= times[0] and times[-1] <= wall[1] + 10**10
    # mcap-ros2-support's decoder on the .mcap
    got2 = mcap_ros2_messages(bag / "rec_0.mcap")
    assert len(got2) == total
    for topic, msgs in sent.items():
        mine = [(lt, pt, m) for tp, lt, pt, m in got2 if tp == topic]
        assert [content(m) for _, _, m in mine] == [content(m) for m in msgs], topic
        # publish_time is the DDS source timestamp: not after reception
        assert all(pt <= lt + 5_000_000 for lt, pt, _ in mine), topic
    from lapcam_nodes.bag import BagReader

    info = BagReader(bag).topic_info()
    assert "best_effort" in info["/camera/image_raw"].offered_qos_profiles
    assert "transient_local" in info["/lapcam/estop"].offered_qos_profiles


# ----------------------------------------------------------------------------- (b) signals
def _publish_for(n, ex, pubs, seconds: float, sent: list, stop_at=None):
    from std_msgs.msg import String

    t_start = time.monotonic()
    k = 0
    while time.monotonic() - t_start < seconds:
        pace(ex, t_start + 0.005 * k)
        s = String(data=f"message {k} " + "y" * (k % 50))
        pubs.publish(s)
        sent.append((time.monotonic(), s))
        k += 1
        if stop_at is not None and stop_at():
            return


def test_sigterm_closes_bag_cleanly(node, procs, tmp_path):
    from std_msgs.msg import String

    from lapcam_nodes.common import RELIABLE_QOS
    from lapcam_nodes.bag import BagReader

    n, ex = node
    pub = n.create_publisher(String, "/chatter", RELIABLE_QOS)
    bag = tmp_path / "term"
    rec = recorder(tmp_path, bag, ["all"])
    procs.append(rec)
    wait_matched(n, ex, [pub], rec)
    sent: list = []
    _publish_for(n, ex, pub, 1.0, sent)
    wait_on_disk(n, ex, bag, len(sent), 20, rec)
    assert rec.stop(signal.SIGTERM) == 0
    r = BagReader(bag)
    # "all" also records the recorder's own /diagnostics
    chatter = sum(1 for _ in r.messages(["/chatter"]))
    assert r.complete and r.check(verify=True).ok and chatter == len(sent)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == r.message_count and "lapcam.provisional" not in meta["custom_data"]
    got = anyreader_messages(bag)
    assert [m.data for tp, _, m in got if tp == "/chatter"] == [s.data for _, s in sent]
    assert f"/chatter={len(sent)} of {len(sent)} published" in logtext(rec)


def test_sigkill_then_recover_keeps_complete_chunks(node, procs, tmp_path):
    from std_msgs.msg import String

    from lapcam_nodes.common import RELIABLE_QOS
    from lapcam_nodes.bag import BagReader

    n, ex = node
    pub = n.create_publisher(String, "/chatter", RELIABLE_QOS)
    bag = tmp_path / "killed"
    rec = recorder(tmp_path, bag, ["/chatter"], extra=["-p", "flush_period:=0.5"])
    procs.append(rec)
    wait_matched(n, ex, [pub], rec)
    sent: list = []
    # publish until at least 600 messages are on disk (several chunks), then kill mid-stream
    last = [0.0]

    def enough():
        if time.monotonic() - last[0] < 0.3:
            return False
        last[0] = time.monotonic()
        return len(sent) > 800 and readable_count(bag) >= 600

    _publish_for(n, ex, pub, 30.0, sent, stop_at=enough)
    t_kill = time.monotonic()
    os.killpg(rec.proc.pid, signal.SIGKILL)
    rec.proc.wait(10)
    assert rec.proc.returncode == -signal.SIGKILL

    cut = BagReader(bag)
    assert not cut.complete
    readable = [(t, d) for _, _, t, d in cut.messages()]
    whole = complete_chunk_messages(bag / "killed_0.mcap")
    assert len(readable) == whole >= 600
    # at most the open chunk (flush_period 0.5 s) was lost: what was sent 2 s before the kill is there
    assert len(readable) >= sum(1 for ts, _ in sent if ts < t_kill - 2.0)

    out = tmp_path / "recovered"
    res = subprocess.run([sys.executable, "-m", "lapcam_nodes.bag.cli", "recover", str(bag), str(out)],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 0, res.stderr
    assert f"recovered {whole} messages" in res.stdout
    r = BagReader(out)
    assert r.complete and r.check(verify=True).ok and r.message_count == whole
    got = anyreader_messages(out)  # a valid bag for a third-party reader
    assert [m.data for _, _, m in got] == [s.data for _, s in sent[:whole]]
    assert [t for _, t, _ in got] == [t for t, _ in readable]


# ----------------------------------------------------------------------------- (c) playback
def rosbags_bag(path: Path) -> list[tuple[str, int, bytes]]:
    """A bag written by rosbags (not by this project): 2 s of 100 Hz joint states and
    10 Hz strings; returns (topic, log time, CDR) in time order."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    String = ts.types["std_msgs/msg/String"]
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    out = []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cs = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for k in range(200):
            t = T0 + k * 10_000_000
            j = JointState(header=Header(stamp=Time(sec=k, nanosec=7), frame_id="base"), name=["a", "b"],
                           position=np.array([k, -k], dtype=np.float64), velocity=np.array([], dtype=np.float64),
                           effort=np.array([], dtype=np.float64))
            raw = bytes(ts.serialize_cdr(j, "sensor_msgs/msg/JointState"))
            w.write(cj, t, raw)
            out.append(("/joint_states", t, raw))
            if k % 10 == 5:
                raw = bytes(ts.serialize_cdr(String(data=f"chat {k} ✓"), "std_msgs/msg/String"))
                w.write(cs, t + 1000, raw)
                out.append(("/chatter", t + 1000, raw))
    return out


class Sink:
    """Test-side subscriber: raw bytes + DDS reception time per topic, and /clock."""

    def __init__(self, node, topics: dict[str, tuple[type, object]]):
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock

        self.got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        self.clock: list[int] = []
        for topic, (cls, qos) in topics.items():
            if isinstance(qos, QoSProfile):  # keep its reliability, but a deep queue: the test
                qos = QoSProfile(depth=1000, reliability=qos.reliability, durability=qos.durability)
            else:                            # executor is slower than the player under load
                qos = 1000
            node.create_subscription(cls, topic, lambda d, info, t=topic: self.got[t].append(
                (info["received_timestamp"], d)), qos, raw=True)
        node.create_subscription(Clock, "/clock", lambda m: self.clock.append(
            m.clock.sec * 1_000_000_000 + m.clock.nanosec), 1000)

    def count(self) -> int:
        return sum(len(v) for v in self.got.values())


def replay(tmp_path, bag: Path, *args: str, name="replay") -> NodeProcess:
    return NodeProcess(["bash", str(REPO / "scripts/replay.sh"), str(bag), "--wait-for", "bag_test", *args],
                       dict(os.environ), tmp_path, name)


def play_and_collect(node, procs, tmp_path, bag, topics, expect: int, *args, name="replay"):
    n, ex = node
    sink = Sink(n, topics)
    proc = replay(tmp_path, bag, *args, name=name)
    procs.append(proc)
    until(n, ex, lambda: sink.count() >= expect, 60, f"{expect} messages", proc)
    until(n, ex, lambda: not proc.alive(), 30, "the player to finish", proc)
    assert proc.proc.returncode == 0, logtext(proc)[-2000:]
    ex.spin_once(timeout_sec=0)  # anything else already queued
    return sink, proc


def _slope(pairs) -> float:
    """Least-squares d(receive time)/d(bag time): 1/rate, robust to a late message."""
    x = np.array([p[0] for p in pairs], dtype=float) * 1e-9
    y = np.array([p[1] for p in pairs], dtype=float) * 1e-9
    return float(np.polyfit(x - x[0], y - y[0], 1)[0])


def test_player_replays_rosbags_bag_with_clock(node, procs, tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    bag = tmp_path / "rb"
    sent = rosbags_bag(bag)
    topics = {"/joint_states": (JointState, 10), "/chatter": (String, 10)}
    sink, _ = play_and_collect(node, procs, tmp_path, bag, topics, len(sent))
    for topic in topics:
        assert same_cdr([d for _, d in sink.got[topic]], [d for tp, _, d in sent if tp == topic]), topic
    # /clock follows the bag: from its start to its last message, never backwards, ~100 Hz
    c = np.array(sink.clock)
    assert c[0] >= T0 and c[-1] == sent[-1][1] and np.all(np.diff(c) >= 0)
    assert len(c) >= 150 and np.max(np.diff(c)) <= 60_000_000
    # original timing: receive times track bag times at 1x
    pairs = [(t, sink.got["/joint_states"][i][0]) for i, (_, t, _) in
             enumerate([s for s in sent if s[0] == "/joint_states"])]
    assert _slope(pairs) == pytest.approx(1.0, abs=0.05)
    span = (pairs[-1][1] - pairs[0][1]) * 1e-9
    assert 1.7 <= span <= 2.5  # 1.99 s in the bag; a machine stall can shift an end


def test_player_replays_our_bag_byte_for_byte(node, procs, tmp_path):
    from rclpy.serialization import deserialize_message, serialize_message

    from lapcam_nodes.common import SENSOR_QOS
    from lapcam_nodes.msgtypes import get_message
    from lapcam_nodes.bag import BagReader, BagWriter
    from lapcam_nodes.bag.writer import qos_from_rclpy

    msgs = make_messages()  # images, joint states, unicode strings, a lapcam type
    bag = tmp_path / "ours"
    with BagWriter(bag) as w:
        for topic, typ, _, _ in msgs:
            w.add_topic(topic, typ, [qos_from_rclpy(SENSOR_QOS)] if topic == "/camera/image_raw" else None)
        for topic, _, m, t in msgs:
            w.write(topic, serialize_message(m), t)
    recorded = {}
    for topic, _, _, d in BagReader(bag).messages():
        recorded.setdefault(topic, []).append(d)
    topics = {t: (get_message(ty), SENSOR_QOS if t == "/camera/image_raw" else 10) for t, ty, _, _ in msgs}
    sink, _ = play_and_collect(node, procs, tmp_path, bag, topics, len(msgs))
    for topic, datas in recorded.items():
        assert same_cdr([d for _, d in sink.got[topic]], datas), topic
        cls = topics[topic][0]
        assert [content(deserialize_message(d, cls)) for _, d in sink.got[topic]] == \
            [content(m) for tp, _, m, _ in msgs if tp == topic]
    assert sink.clock and sink.clock[-1] == msgs[-1][3]


def test_player_rate_start_filter_remap(node, procs, tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    bag = tmp_path / "rb"
    sent = rosbags_bag(bag)
    js = [(t, d) for tp, t, d in sent if tp == "/joint_states"]
    # rate 2: half the span
    sink, _ = play_and_collect(node, procs, tmp_path, bag, {"/joint_states": (JointState, 10)}, len(js),
                               "--rate", "2", "--topics", "/joint_states", name="rate2")
    got = sink.got["/joint_states"]
    assert same_cdr([d for _, d in got], [d for _, d in js])
    assert _slope([(t, r) for (t, _), (r, _) in zip(js, got)]) == pytest.approx(0.5, abs=0.05)
    assert (got[-1][0] - got[0][0]) * 1e-9 == pytest.approx(0.995, abs=0.25)
    c = np.array(sink.clock)
    assert c[-1] == js[-1][0] and np.all(np.diff(c) >= 0)

    # start offset 1.2 s, only /chatter, remapped
    sink, proc = play_and_collect(node, procs, tmp_path, bag, {"/remapped/chatter": (String, 10)},
                                  sum(1 for tp, t, _ in sent if tp == "/chatter" and t >= T0 + 1_200_000_000),
                                  "--start", "1.2", "--topics", "/chatter", "--remap", "/chatter:=/remapped/chatter",
                                  name="offset")
    want = [d for tp, t, d in sent if tp == "/chatter" and t >= T0 + 1_200_000_000]
    assert same_cdr([d for _, d in sink.got["/remapped/chatter"]], want) and len(want) == 8
    assert min(sink.clock) >= T0 + 1_200_000_000
    log = logtext(proc)
    assert "/chatter -> /remapped/chatter" in log and "/joint_states" not in log.split("playing")[0]


# ----------------------------------------------------------------------------- (d) replay through the stack
def _ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _tips(reader, topic: str) -> dict[int, tuple[bool, float, float]]:
    """The tracker's tool tips by image stamp: (visible, u, v)."""
    return {_ns(m): (bool(m.visible), m.u, m.v) for _, _, _, m in reader.decoded(topics=[topic])}


def _visible_at(tips: dict[int, tuple[bool, float, float]], t: int) -> bool | None:
    """Whether the tip of the latest frame taken at or before t was visible (None: none yet)."""
    before = [s for s in tips if s <= t]
    return tips[max(before)][0] if before else None


@pytest.mark.timeout(240)
def test_replay_sim_run_through_stack(procs, tmp_path):
    """Record 5 s of the closed loop (320x240), replay it at half speed through
    tool_tracker + controller on the bag's /clock, compare the commanded joint
    velocities at matching stamps.

    The replay is open loop: joint states come from the bag and the tracker sees the same
    images (same stamps), so the controller gets the same inputs; only which sample is
    the latest at a 10 ms tick can differ (DDS delivery order vs /clock), and the QP's
    acceleration limit carries such a difference on for a few cycles. With k_f = 1.5/s a
    one-tick (10 ms) shift changes a converging command by ~1.5-5 %, a one-frame (33 ms)
    shift at a motion onset by more, for a tick or two. Tolerance: over the ticks where
    the recorded command moves the arm (|qdot| >= 1e-3 rad/s), the median of
    |qdot_replay - qdot_recorded| is <= 10 % of the median |qdot_recorded|, the total
    (L1) difference <= 25 % of the total command, and the modes agree at >= 90 % of the
    ticks where either controller moves the arm and both had the same tool visibility
    (compared from the later of the two controllers' first tracking ticks on).
    The tracker is deterministic in the frames it gets: where the live and the replayed
    tracker each processed every image, their tool tips must be the same. A tracker that
    skipped frames (a loaded machine) can keep or lose its track where the other does not,
    so the ticks whose latest tips differ in visibility compare the trackers, not the
    controllers: they are counted, at most half of the ticks may be such, and they are left
    out of the mode and command comparisons.
    Half speed because this 2-core machine runs the tracker, controller, player and
    recorder together; under load the controller still skips ticks (not compared; at
    least 40 % of the ticks and 150 must be).
    """
    from lapcam_nodes.bag import BagReader

    env = dict(os.environ)
    run = tmp_path / "sim_run"
    sim = NodeProcess(["bash", str(REPO / "scripts/sim_stack.sh"), "--duration", "5", "--small", "--record", str(run)],
                      env, tmp_path, "sim_stack")
    procs.append(sim)
    assert sim.proc.wait(150) == 0, logtext(sim)[-3000:]
    r = BagReader(run)
    assert r.complete
    status0 = {_ns(m): m for _, _, _, m in r.decoded(topics=["/lapcam/controller/status"])}
    assert len(status0) > 250

    out = tmp_path / "replayed"
    rep = NodeProcess(["bash", str(REPO / "scripts/replay.sh"), str(run), "--stack", "--rate", "0.5",
                       "--record", str(out)], env, tmp_path, "replay_stack")
    procs.append(rep)
    assert rep.proc.wait(120) == 0, logtext(rep)[-3000:]
    r2 = BagReader(out)
    assert r2.complete, logtext(rep)[-2000:]
    info, info0 = r2.topic_info(), r.topic_info()
    assert info["/replay/velocity_controller/commands"].count > 200
    assert info["/replay/lapcam/tool_tip"].count > 100
    assert "/velocity_controller/commands" not in logtext(rep).split("playing")[0]  # never replayed
    status1 = {_ns(m): m for _, _, _, m in r2.decoded(topics=["/replay/lapcam/controller/status"])}

    # From the later of the two controllers' first tracking ticks on: before it, either can
    # hold on inputs that DDS discovery had not yet delivered to it (the live controller's
    # camera or tool tips, which the recorder had; in the replay, the tool tips of a tracker
    # whose publisher had not yet matched the controller: the player waits for its own
    # subscribers only).
    t_track = max(min(t for t, m in status0.items() if m.mode == 1),
                  min((t for t, m in status1.items() if m.mode == 1), default=0))
    t0 = np.array(sorted(t for t in status0 if t >= t_track))
    pairs = []
    for t, m in sorted(status1.items()):
        if t < t_track:
            continue
        i = int(np.argmin(np.abs(t0 - t)))
        if abs(int(t0[i]) - t) <= 5_000_000:
            pairs.append((status0[int(t0[i])], m))
    # a starved controller skips ticks (its timer does not catch up); those are not compared
    assert len(pairs) >= max(150, 0.4 * len(t0)), (len(pairs), len(t0))
    # modes are compared where either controller moves the arm: where both command ~0 (a
    # converged deadband tick live, a hold in the replay, or the reverse), a different
    # label is no different motion. Under CI load 25 % of the ticks were such once.
    live_or_replay_moves = [max(np.linalg.norm(a.joint_velocity_cmd), np.linalg.norm(b.joint_velocity_cmd)) >= 1e-3
                            for a, b in pairs]
    n_images = info0["/camera/image_raw"].count
    tips0, tips1 = _tips(r, "/lapcam/tool_tip"), _tips(r2, "/replay/lapcam/tool_tip")
    common = sorted(set(tips0) & set(tips1))
    tip_agree = float(np.mean([tips0[t][0] == tips1[t][0] for t in common]))
    print(f"tool tips: {len(tips0)} live, {len(tips1)} replayed of {n_images} images; visibility agrees on "
          f"{100 * tip_agree:.1f} % of the {len(common)} frames both processed")
    if len(tips0) == len(tips1) == n_images:   # the same frames, so the same tips
        for t in common:
            assert tips0[t][0] == tips1[t][0] and np.allclose(tips0[t][1:], tips1[t][1:], equal_nan=True), t
    same_input = [_visible_at(tips0, _ns(a)) == _visible_at(tips1, _ns(a)) for a, _ in pairs]
    assert np.mean(same_input) >= 0.5, np.mean(same_input)
    compared = [a.mode == b.mode for (a, b), mv, si in zip(pairs, live_or_replay_moves, same_input) if mv and si]
    same_mode = float(np.mean(compared))
    q0 = np.array([a.joint_velocity_cmd for (a, _), si in zip(pairs, same_input) if a.mode == 1 and si])
    q1 = np.array([b.joint_velocity_cmd for (a, b), si in zip(pairs, same_input) if a.mode == 1 and si])
    n0, d = np.linalg.norm(q0, axis=1), np.linalg.norm(q1 - q0, axis=1)
    moving = n0 >= 1e-3
    assert moving.sum() >= 20, "the recorded run hardly moved"
    med = float(np.median(d[moving]) / np.median(n0[moving]))
    l1 = float(d.sum() / n0.sum())
    print(f"replay vs recorded: from t = {t_track * 1e-9:.2f} s, {len(pairs)} of {len(t0)} ticks matched, "
          f"{len(pairs) - sum(same_input)} with a different tool visibility, modes agree {100 * same_mode:.1f} % "
          f"of {len(compared)}, "
          f"{moving.sum()} moving ticks: median |dq|/median |q| {100 * med:.1f} %, L1 {100 * l1:.1f} %")
    print("mode mismatches (live mode, live reason, replay mode, replay reason, either moving):",
          Counter((a.mode, a.reason, b.mode, b.reason, mv) for (a, b), mv in zip(pairs, live_or_replay_moves)
                  if a.mode != b.mode).most_common(8))
    assert same_mode >= 0.9
    assert med <= 0.10
    assert l1 <= 0.25
