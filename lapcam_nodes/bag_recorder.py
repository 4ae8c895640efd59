"""bag_recorder: record topics to a rosbag2-compatible MCAP bag, bytes straight from DDS.

Subscriptions are raw (serialized CDR, no deserialize/serialize), matched to each
publisher's reliability so best-effort camera topics are received (rosbag2's
adaptive QoS). New topics are picked up as they appear (graph polled every
``discovery_period`` s); what a topic published before the recorder matched it is
not in the bag, as with ``ros2 bag record``. SIGINT/SIGTERM close the bag cleanly;
after a hard kill the bag holds everything up to the last flushed chunk (chunks are
closed at least every ``flush_period`` s) and ``python -m lapcam_nodes.bag.cli recover
BAG OUT`` makes it whole.

Counting, so "published vs recorded" needs nothing from the publishers: each DDS
sample carries its writer's publication sequence number, so for a topic with one
writer ``first - 1`` samples were published before we matched, ``last - first + 1``
while we listened, and any gap between them is a drop; DDS "message lost" events are
counted too. The counts, and the recorder's own CPU time, go to the closing log line
and to ``custom_data["lapcam.recorder"]`` (JSON) in metadata.yaml.

Writing runs on its own thread behind a queue bounded in bytes (``queue_max_mb``), so a
slow disk never stalls reception and never grows memory without bound: when the queue
is full the newest message is dropped and counted (``queue_dropped`` per topic).
``write_limit_mbps`` caps the write rate (a slow disk, for tests and benchmarks).
``compression_level``: zstd level of the chunks, 1 by default (zstd's own default, 3,
costs the writer thread about three times the CPU on camera images; docs/bags.md).

``compress``: Image topics recorded as ``<topic>/compressed``
(sensor_msgs/CompressedImage, ``compress_format`` jpeg or png, as image_transport's
compressed plugin publishes them) instead of raw, for long recordings.

log_time is the node clock at reception (simulated time with use_sim_time, as
rosbag2 does); publish_time is the sample's DDS source timestamp (wall clock).

    python -m lapcam_nodes.bag_recorder --ros-args -p output:=/tmp/run1 -p topics:="['all']"
"""
from __future__ import annotations

import json
import signal
import sys
import time
from dataclasses import asdict, dataclass

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from lapcam_nodes.common import OK, WARN, Health, declare
from lapcam_nodes.msgtypes import get_message
from lapcam_nodes.topics import topic_pattern
from lapcam_nodes.bag import BagError, BagWriter
from lapcam_nodes.bag.image_compress import COMPRESSED_TYPE, IMAGE_TYPE, compressor
from lapcam_nodes.bag.write_queue import WriteQueue
from lapcam_nodes.bag.writer import qos_from_rclpy

STATS_KEY = "lapcam.recorder"


@dataclass
class TopicStats:
    """Per-topic counts; the sequence figures are valid while ``single_writer``."""

    recorded: int = 0        # written to the bag
    received: int = 0        # taken from DDS
    first_seq: int | None = None
    last_seq: int | None = None
    gaps: int = 0            # samples missing between first_seq and last_seq
    lost_events: int = 0     # DDS message-lost count (best-effort readers)
    queue_dropped: int = 0   # received, but the write queue was full
    write_failed: int = 0    # received, but compressing or writing it failed
    single_writer: bool = True
    recorded_as: str = ""    # the bag topic (differs for compressed images)

    def on_seq(self, seq: int | None) -> None:
        if seq is None or not self.single_writer:
            return
        if self.last_seq is None:
            self.first_seq = self.last_seq = seq
        elif seq > self.last_seq:
            self.gaps += seq - self.last_seq - 1
            self.last_seq = seq
        else:  # a second writer (or a restarted one): numbers no longer mean one stream
            self.single_writer = False

    @property
    def published(self) -> int | None:
        """Samples the writer published up to the last one we got (single writer only)."""
        return self.last_seq if self.single_writer and self.last_seq is not None else None

    @property
    def before_subscribed(self) -> int | None:
        return self.first_seq - 1 if self.single_writer and self.first_seq is not None else None

    def summary(self) -> dict:
        d = asdict(self)
        d.update(published=self.published, before_subscribed=self.before_subscribed,
                 dropped=self.gaps if self.single_writer else None)
        return d


class BagRecorder(Node):
    def __init__(self):
        super().__init__("bag_recorder")
        p = declare(self, output="", topics=["all"], exclude=["/rosout", "/parameter_events"],
                    compression="zstd", compression_level=1, discovery_period=0.1, flush_period=1.0, queue_depth=1000,
                    queue_max_mb=256.0, write_limit_mbps=0.0, compress=[""], compress_format="jpeg",
                    jpeg_quality=80, png_level=3)
        if not p["output"]:
            raise ValueError("parameter 'output' (bag folder to create) is required")
        topics = [t for t in p["topics"] if t]
        if not topics:
            raise ValueError("parameter 'topics' is empty (names, or ['all'])")
        self.want_all = "all" in topics
        self.want = {t if t.startswith("/") else "/" + t for t in topics} - {"/all"}
        self.exclude = [topic_pattern(x) for x in p["exclude"] if x]
        self.depth = int(p["queue_depth"])
        self.output = p["output"]
        self.compress = {t if t.startswith("/") else "/" + t for t in p["compress"] if t}
        self.compress_fn = compressor(p["compress_format"], int(p["jpeg_quality"]),
                                      int(p["png_level"])) if self.compress else None
        # trim_cdr off: DDS payloads are exact CDR already (the check is for rclpy's
        # serialize_message output), and it would cost the writer thread per message
        self.writer = BagWriter(p["output"], compression=p["compression"],
                                flush_interval_s=float(p["flush_period"]), trim_cdr=False,
                                compression_level=int(p["compression_level"]))
        self.queue = WriteQueue(self.writer, max_bytes=int(float(p["queue_max_mb"]) * 2**20),
                                write_limit_bytes_s=float(p["write_limit_mbps"]) * 1e6)
        self.stats: dict[str, TopicStats] = {}
        self.subs = {}
        self.wall0 = time.monotonic()
        self.cpu0 = time.process_time()
        self.first_msg: tuple[float, float] | None = None  # (wall, cpu) at the first message
        self.discover()
        # Wall-clock timers: on simulated time nothing would fire before the first /clock.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["discovery_period"], self.discover, clock=steady)
        self.create_timer(float(p["flush_period"]), self.writer.flush, clock=steady)
        Health(self, self.health)
        self.get_logger().info(f"recording {'all topics' if self.want_all else sorted(self.want)} "
                               f"to {p['output']}")

    def health(self):
        self._collect()
        gaps = sum(s.gaps for s in self.stats.values() if s.published is not None)
        lost = sum(s.lost_events for s in self.stats.values())
        qdrop = sum(s.queue_dropped for s in self.stats.values())
        failed = sum(s.write_failed for s in self.stats.values())
        n = sum(s.recorded for s in self.stats.values())
        got = sum(s.received for s in self.stats.values())
        return ((WARN if gaps or lost or qdrop or failed else OK),
                f"{n} messages on {len(self.stats)} topics to {self.output}",
                dict(messages=n, received=got, topics=len(self.stats), dropped=gaps, dds_lost=lost, queue_dropped=qdrop,
                     write_failed=failed, queued_mb=round(self.queue.queued_bytes / 2**20, 1)))

    def _collect(self):
        """Copy the write thread's per-topic counts into the topic stats."""
        qs = self.queue.stats
        for s in self.stats.values():
            s.recorded = qs.written.get(s.recorded_as, 0)
            s.queue_dropped = qs.dropped.get(s.recorded_as, 0)
            s.write_failed = qs.failed.get(s.recorded_as, 0)

    def wanted(self, topic: str) -> bool:
        if any(r.match(topic) for r in self.exclude):
            return False
        return self.want_all or topic in self.want

    def discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or not self.wanted(topic):
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            type_name = types[0]
            if len(types) > 1:
                self.get_logger().warning(f"{topic} has several types {types}; recording {type_name}")
            try:
                msg_type = get_message(type_name)
            except LookupError as e:
                self.get_logger().warning(f"not recording {topic}: type {type_name} unavailable ({e})")
                self.subs[topic] = None
                continue
            offered = [pi.qos_profile for pi in pubs]
            best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                             reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                             else ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
            bag_topic, transform = topic, None
            if topic in self.compress:
                if type_name != IMAGE_TYPE:
                    self.get_logger().warning(f"{topic} is {type_name}, not {IMAGE_TYPE}: recorded uncompressed")
                else:
                    bag_topic, transform, type_name = topic + "/compressed", self.compress_fn, COMPRESSED_TYPE
            self.writer.add_topic(bag_topic, type_name, [qos_from_rclpy(q) for q in offered])
            st = self.stats[topic] = TopicStats(recorded_as=bag_topic)
            events = SubscriptionEventCallbacks(
                message_lost=lambda info, s=st: setattr(s, "lost_events", int(info.total_count)))
            self.subs[topic] = self.create_subscription(
                msg_type, topic, lambda data, info, s=st, f=transform: self.on_message(s, data, info, f),
                qos, raw=True, event_callbacks=events)
            self.get_logger().info(f"recording {topic} [{type_name}]{' as ' + bag_topic if bag_topic != topic else ''} "
                                   f"({'best effort' if best_effort else 'reliable'}"
                                   f"{', transient local' if latched else ''})")

    def on_message(self, st: TopicStats, data: bytes, info: dict, transform=None):
        if self.first_msg is None:
            self.first_msg = (time.monotonic(), time.process_time())
        self.queue.put(st.recorded_as, data, self.get_clock().now().nanoseconds,
                       info.get("source_timestamp") or None, transform)
        if st.received == 0:   # the subscription matched and data flows (discovery can take seconds)
            self.get_logger().info(f"first message on {st.recorded_as}")
        st.received += 1
        st.on_seq(info.get("publication_sequence_number"))

    def report(self) -> dict:
        self._collect()
        wall, cpu = time.monotonic() - self.wall0, time.process_time() - self.cpu0
        out = {"messages": sum(s.recorded for s in self.stats.values()),
               "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
               "cpu_share": round(cpu / wall, 4) if wall > 0 else None,
               "queue": self.queue.stats.summary(),
               "topics": {t: s.summary() for t, s in sorted(self.stats.items())}}
        if self.first_msg is not None:
            w = time.monotonic() - self.first_msg[0]
            c = time.process_time() - self.first_msg[1]
            out.update(recording_wall_s=round(w, 3), recording_cpu_s=round(c, 3),
                       recording_cpu_share=round(c / w, 4) if w > 0 else None)
        return out

    def close(self, drain_timeout: float = 60.0):
        for sub in self.subs.values():  # nothing new while the queue drains
            if sub is not None:
                self.destroy_subscription(sub)
        self.subs = {t: None for t in self.subs}
        left = self.queue.close(drain_timeout)
        if left:
            self.get_logger().error(f"write queue not drained in {drain_timeout:.0f} s: {left} messages dropped")
        rep = self.report()
        self.writer.custom_data[STATS_KEY] = json.dumps(rep, separators=(",", ":"))
        self.writer.close()
        parts = []
        for t, s in sorted(self.stats.items()):
            extra = ""
            if s.published is not None:
                extra = f" of {s.published} published (before subscribed {s.before_subscribed}, dropped {s.gaps})"
            elif not s.single_writer:
                extra = " (several writers: no sequence check)"
            if s.lost_events:
                extra += f" [DDS lost {s.lost_events}]"
            if s.queue_dropped or s.write_failed:
                extra += f" [queue full: dropped {s.queue_dropped}; failed {s.write_failed}]"
            if s.recorded_as != t:
                extra += f" as {s.recorded_as}"
            parts.append(f"{t}={s.recorded}{extra}")
        self.get_logger().info(f"closed bag {self.output}: {rep['messages']} messages; " + "; ".join(parts))
        share = rep.get("recording_cpu_share", rep["cpu_share"])
        self.get_logger().info(
            f"recorder cpu {rep['cpu_s']:.2f} s over {rep['wall_s']:.1f} s wall ({100 * rep['cpu_share']:.1f} %); "
            f"while recording {100 * (share or 0):.1f} %")


def _take_what_arrived(node: BagRecorder, quiet_s: float = 0.1, limit_s: float = 0.5) -> None:
    """Messages DDS already delivered (a reliable publisher saw them acknowledged) sit in
    the readers' caches until taken: take them before closing, so a stop does not lose
    the last ones. Ends when nothing new arrived for ``quiet_s``, or after ``limit_s``."""
    t_end = time.monotonic() + limit_s
    quiet_until = time.monotonic() + quiet_s
    got = sum(s.received for s in node.stats.values())
    while time.monotonic() < min(quiet_until, t_end):
        rclpy.spin_once(node, timeout_sec=0.02)
        now = sum(s.received for s in node.stats.values())
        if now != got:
            got, quiet_until = now, time.monotonic() + quiet_s


def main(args=None) -> int:
    """Spin until SIGINT/SIGTERM, then close the bag before rclpy shuts down (so the
    closing log lines still reach /rosout and nothing races the executor)."""
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []

    def _stop(signum, _frame):
        stop.append(signum)

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        node = BagRecorder()
    except (BagError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        rclpy.shutdown()
        return 2
    try:
        while not stop and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # a second ^C must not cut the close short
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if rclpy.ok():
            _take_what_arrived(node)
        node.close()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
