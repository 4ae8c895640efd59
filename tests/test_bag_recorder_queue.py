"""The recorder when the disk is slower than the stream, and the compressed-image path.

(a) WriteQueue in front of a real BagWriter, throttled below the stream rate: memory
stays within the queue's byte limit, every message is either written or counted as
dropped, and what was written is a valid bag; at a rate the disk keeps up with, nothing
is dropped. (b) The CompressedImage encoder writes what image_transport's compressed
plugin writes (format string, header, decodable JPEG/PNG). (c) Over DDS, a recorder
process throttled to 4 MB/s while 640x480 rgb8 arrives at 30 fps (28 MB/s) keeps its
resident memory bounded and accounts for every published image; a recorder with
``compress`` writes /camera/image_raw/compressed. Waits are for states, never sleeps.
"""
from __future__ import annotations

import os
import signal
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

FRAME = 640 * 480 * 3
T0 = 1_712_345_678_000_000_000


def image_cdr(seed: int, width: int = 640, height: int = 480, encoding: str = "rgb8") -> tuple[bytes, np.ndarray]:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    ch = 1 if encoding == "mono8" else 3
    rng = np.random.default_rng(seed)
    # smooth content with some texture, so JPEG/PNG behave as on camera images
    y, x = np.mgrid[0:height, 0:width]
    base = (np.sin(x / 37.0 + seed) * 60 + np.cos(y / 23.0) * 60 + 128)[..., None]
    pix = np.clip(base + rng.normal(0, 6, (height, width, ch)), 0, 255).astype(np.uint8)
    msg = Image(height=height, width=width, encoding=encoding, is_bigendian=0, step=width * ch)
    msg.header.frame_id = "camera_optical"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + seed, 5000
    msg.data = pix.tobytes()
    return bytes(serialize_message(msg)), pix


# ----------------------------------------------------------------------------- (a) queue
@pytest.mark.timeout(60)
def test_slow_disk_bounded_memory_counted_drops(tmp_path):
    from lapcam_nodes.bag import BagReader, BagWriter
    from lapcam_nodes.bag.write_queue import WriteQueue

    payload, _ = image_cdr(0)
    limit = 16 * 2**20
    n = 150  # 138 MB offered as fast as the test can make fresh buffers
    bag = tmp_path / "slow"
    tracemalloc.start()
    with BagWriter(bag, compression="none") as w:
        w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        q = WriteQueue(w, max_bytes=limit, write_limit_bytes_s=20e6)
        accepted = 0
        for i in range(n):
            accepted += q.put("/camera/image_raw", bytes(bytearray(payload)), T0 + i)
            assert q.queued_bytes <= limit
        assert q.close(timeout=30) == 0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    st = q.stats
    written, dropped = st.written["/camera/image_raw"], st.dropped["/camera/image_raw"]
    assert written == accepted and written + dropped == n and dropped > 50, (written, dropped)
    assert st.peak_bytes <= limit
    # everything Python allocated at once: the queue's limit plus a few frames in flight
    assert peak < limit + 8 * len(payload), peak / 2**20
    r = BagReader(bag)
    assert r.complete and r.message_count == written
    assert [t for _, _, t, _ in r.messages()] == sorted(t for _, _, t, _ in r.messages())


@pytest.mark.timeout(60)
def test_no_drops_while_the_disk_keeps_up(tmp_path):
    from lapcam_nodes.bag import BagReader, BagWriter
    from lapcam_nodes.bag.write_queue import WriteQueue

    payload, _ = image_cdr(1)
    bag = tmp_path / "ok"
    with BagWriter(bag) as w:
        w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        q = WriteQueue(w, max_bytes=64 * 2**20, write_limit_bytes_s=60e6)  # stream: 28 MB/s
        t0 = time.monotonic()
        for i in range(45):  # 1.5 s at 30 fps
            while time.monotonic() < t0 + i / 30:
                time.sleep(0.002)
            assert q.put("/camera/image_raw", payload, T0 + i)
        assert q.drain(timeout=30)
        q.close()
    assert q.stats.dropped == {} and q.stats.written["/camera/image_raw"] == 45
    assert BagReader(bag).message_count == 45


@pytest.mark.timeout(30)
def test_failed_transform_is_counted_not_fatal(tmp_path):
    from lapcam_nodes.bag import BagReader, BagWriter
    from lapcam_nodes.bag.image_compress import compressor
    from lapcam_nodes.bag.write_queue import WriteQueue

    good, _ = image_cdr(2, 64, 48)
    bad, _ = image_cdr(3, 64, 48)
    bad = bad[:200]  # cut: not a whole Image
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/c/compressed", "sensor_msgs/msg/CompressedImage")
        q = WriteQueue(w)
        comp = compressor("jpeg")
        for i, d in enumerate([good, bad, good]):
            q.put("/c/compressed", d, T0 + i, transform=comp)
        q.close(timeout=10)
    assert q.stats.written == {"/c/compressed": 2} and q.stats.failed == {"/c/compressed": 1}
    assert BagReader(tmp_path / "b").message_count == 2


# ----------------------------------------------------------------------------- (b) compressed images
@pytest.mark.timeout(30)
@pytest.mark.parametrize("fmt", ["jpeg", "png"])
@pytest.mark.parametrize("encoding", ["rgb8", "mono8"])
def test_compressed_image_as_image_transport_writes_it(fmt, encoding):
    import cv2
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CompressedImage

    from lapcam_nodes.bag.image_compress import compressor

    data, pix = image_cdr(4, 160, 120, encoding)
    msg = deserialize_message(compressor(fmt)(data), CompressedImage)
    target = "mono8" if encoding == "mono8" else "bgr8"
    assert msg.format == f"{encoding}; {fmt} compressed {target}"
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == ("camera_optical", 104, 5000)
    back = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
    if encoding == "rgb8":
        back = cv2.cvtColor(back, cv2.COLOR_BGR2RGB)
    back = back.reshape(pix.shape)
    err = np.abs(back.astype(int) - pix).mean()
    assert err == 0 if fmt == "png" else err < 8, err  # JPEG smooths the sigma-6 noise away
    assert len(msg.data) < pix.size


# ----------------------------------------------------------------------------- (c) over DDS
def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@pytest.fixture
def dds(ros_context):
    from rclpy.node import Node

    ctx, ex = ros_context
    n = Node("bag_queue_test", context=ctx)
    ex.add_node(n)
    started = []
    yield n, ex, started
    for p in started:
        if p.alive():
            p.stop()
    n.destroy_node()


def _recorder(tmp_path: Path, out: Path, topics: list[str], *params: str):
    from dds_utils import NodeProcess

    tl = "[" + ", ".join(f"'{t}'" for t in topics) + "]"
    return NodeProcess.module("lapcam_nodes.bag_recorder", ["-p", f"output:={out}", "-p", f"topics:={tl}",
                                                            *(a for p in params for a in ("-p", p))],
                              dict(os.environ), tmp_path, "recorder")


def _stream(n, ex, pubs, seconds: float, rss_of=None):
    """Publish pre-serialized 640x480 rgb8 frames at 30 fps and JointState at 100 Hz (wall time)."""
    from sensor_msgs.msg import JointState

    frames = [image_cdr(i)[0] for i in range(3)]
    sent = {"img": 0, "js": 0}
    rss = []
    t0 = time.monotonic()
    k = 0
    while k < seconds * 100:
        due = t0 + k / 100
        while time.monotonic() < due:
            ex.spin_once(timeout_sec=max(0.0, min(due - time.monotonic(), 0.004)))
        pubs["js"].publish(JointState(name=["j1"], position=[float(k)]))
        sent["js"] += 1
        if k % 10 in (0, 3, 6):
            pubs["img"].publish(frames[k % 3])  # serialized bytes: rclpy publishes them as they are
            sent["img"] += 1
        if rss_of is not None and k % 50 == 0:
            rss.append(_rss_mb(rss_of))
        k += 1
    return sent, rss


def _stats(bag: Path) -> dict:
    import json

    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return json.loads(meta["custom_data"]["lapcam.recorder"])


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_throttled_recorder_bounded_memory_and_every_image_accounted(dds, tmp_path):
    from dds_utils import wait_until
    from rclpy.duration import Duration
    from sensor_msgs.msg import Image, JointState

    from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS

    n, ex, started = dds
    pubs = {"img": n.create_publisher(Image, "/camera/image_raw", SENSOR_QOS),
            "js": n.create_publisher(JointState, "/joint_states", RELIABLE_QOS)}
    bag = tmp_path / "throttled"
    rec = _recorder(tmp_path, bag, ["/camera/image_raw", "/joint_states"], "write_limit_mbps:=4.0",
                    "queue_max_mb:=24.0")
    started.append(rec)
    wait_until(n, ex, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 30,
               "recorder subscribed")
    rss0 = _rss_mb(rec.proc.pid)
    sent, rss = _stream(n, ex, pubs, 6.0, rss_of=rec.proc.pid)
    # the reliable stream's last messages are in the recorder's reader before it is stopped
    assert pubs["js"].wait_for_all_acked(Duration(seconds=30)), "joint states not acknowledged"
    assert rec.stop(signal.SIGINT, timeout=60) == 0, rec.log()[-2000:]
    st = _stats(bag)
    img = st["topics"]["/camera/image_raw"]
    assert img["published"] == sent["img"], img
    # every published image is recorded, dropped by the full queue, or a counted DDS gap
    assert img["recorded"] + img["queue_dropped"] + img["dropped"] + img["before_subscribed"] == sent["img"], img
    assert img["queue_dropped"] > sent["img"] // 3, img   # 4 MB/s cannot keep up with 28 MB/s
    assert st["queue"]["peak_queued_bytes"] <= 24 * 2**20
    # resident memory: the 24 MiB queue plus DDS buffers, never the 166 MB that was offered
    assert max(rss) - rss0 < 24 + 80, (rss0, rss)
    js = st["topics"]["/joint_states"]
    assert js["recorded"] + js["queue_dropped"] == sent["js"] and js["dropped"] == 0, js
    from lapcam_nodes.bag import BagReader

    assert BagReader(bag).topic_info()["/camera/image_raw"].count == img["recorded"]


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_recorder_records_camera_topic_compressed(dds, tmp_path):
    from dds_utils import wait_until
    from sensor_msgs.msg import CompressedImage, Image, JointState

    from lapcam_nodes.bag import BagReader
    from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS

    n, ex, started = dds
    pubs = {"img": n.create_publisher(Image, "/camera/image_raw", SENSOR_QOS),
            "js": n.create_publisher(JointState, "/joint_states", RELIABLE_QOS)}
    bag = tmp_path / "compressed"
    rec = _recorder(tmp_path, bag, ["all"], "compress:=['/camera/image_raw']", "compress_format:=jpeg")
    started.append(rec)
    wait_until(n, ex, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 30,
               "recorder subscribed")
    sent, _ = _stream(n, ex, pubs, 2.0)
    assert rec.stop(signal.SIGINT, timeout=60) == 0, rec.log()[-2000:]
    r = BagReader(bag)
    info = r.topic_info()
    assert "/camera/image_raw" not in info
    assert info["/camera/image_raw/compressed"].type == "sensor_msgs/msg/CompressedImage"
    st = _stats(bag)["topics"]["/camera/image_raw"]
    assert st["recorded_as"] == "/camera/image_raw/compressed"
    assert info["/camera/image_raw/compressed"].count == st["recorded"] == sent["img"] - st["dropped"]
    msgs = [m for _, _, _, m in r.decoded(topics=["/camera/image_raw/compressed"])]
    assert isinstance(msgs[0], CompressedImage) and msgs[0].format == "rgb8; jpeg compressed bgr8"
    assert sum(len(m.data) for m in msgs) < 0.2 * FRAME * len(msgs)


@pytest.mark.dds
@pytest.mark.timeout(120)
def test_record_sh_skips_sim_camera_and_compresses(dds, tmp_path):
    """scripts/record.sh leaves /sim/camera/image_raw out (camera_stream republishes it) and
    --compress records a camera topic as <topic>/compressed."""
    from dds_utils import REPO, NodeProcess, wait_until
    from rclpy.duration import Duration
    from sensor_msgs.msg import Image, JointState

    from lapcam_nodes.bag import BagReader
    from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS

    n, ex, started = dds
    pubs = {"img": n.create_publisher(Image, "/camera/image_raw", SENSOR_QOS),
            "sim": n.create_publisher(Image, "/sim/camera/image_raw", SENSOR_QOS),
            "js": n.create_publisher(JointState, "/joint_states", RELIABLE_QOS)}
    bag = tmp_path / "rec"
    rec = NodeProcess(["bash", str(REPO / "scripts/record.sh"), str(bag), "--compress", "/camera/image_raw"],
                      dict(os.environ), tmp_path, "record_sh")
    started.append(rec)
    wait_until(n, ex, lambda: pubs["img"].get_subscription_count() > 0 and pubs["js"].get_subscription_count() > 0,
               30, "record.sh subscribed")
    frame, _ = image_cdr(5, 64, 48)
    for k in range(20):
        pubs["img"].publish(frame)
        pubs["sim"].publish(frame)
        pubs["js"].publish(JointState(name=["j1"], position=[float(k)]))
        ex.spin_once(timeout_sec=0.02)
    assert pubs["sim"].get_subscription_count() == 0
    assert pubs["js"].wait_for_all_acked(Duration(seconds=30)), "joint states not acknowledged"
    assert rec.stop(signal.SIGINT, timeout=60) == 0, rec.log()[-2000:]
    info = BagReader(bag).topic_info()
    assert "/sim/camera/image_raw" not in info and "/camera/image_raw" not in info
    assert info["/camera/image_raw/compressed"].type == "sensor_msgs/msg/CompressedImage"
    st = _stats(bag)["topics"]
    assert info["/camera/image_raw/compressed"].count == st["/camera/image_raw"]["recorded"] > 0
    assert info["/joint_states"].count == 20


@pytest.mark.timeout(60)
def test_zstd_level_is_per_writer(tmp_path):
    """BagWriter's compression_level reaches mcap's chunk compression, for that writer only."""
    import zstandard

    from lapcam_nodes.bag import BagReader, BagWriter
    from lapcam_nodes.bag.schema import BagError

    payload, _ = image_cdr(6)
    sizes = {}
    for level in (1, 19, None):
        bag = tmp_path / f"l{level}"
        with BagWriter(bag, compression_level=level) as w:
            w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
            for i in range(3):
                w.write("/camera/image_raw", payload, T0 + i)
        sizes[level] = next(bag.glob("*.mcap")).stat().st_size
        assert BagReader(bag).check(verify=True).messages == 3
    assert sizes[19] < sizes[None] < sizes[1], sizes
    assert zstandard.compress(b"x" * 1000) == zstandard.ZstdCompressor(level=3).compress(b"x" * 1000)
    with pytest.raises(BagError):
        BagWriter(tmp_path / "bad", compression_level=99)
