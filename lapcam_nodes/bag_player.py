"""bag_player: republish a bag with its original timing, and drive /clock from it.

Messages go out as the recorded CDR bytes (no decode), with each topic's recorded
QoS, at ``rate`` times the recorded speed, from ``start_offset`` seconds into the
bag (``duration`` > 0 stops that many bag seconds later), optionally looped,
filtered (``topics``: keep only these; ``exclude``: drop these, names or regular
expressions) and remapped (``remap: ["/a:=/b"]``). Timing follows the log time
(reception time at the recorder) in file order, which is time order for bags from
our recorder and rosbag2.

With ``publish_clock`` it publishes /clock from the bag's timeline (at
``clock_rate`` Hz between messages, and at each new message time just before that
message), so nodes started with use_sim_time follow the bag: that is how recorded
runs are replayed through the stack (scripts/replay.sh --stack). A recorded /clock
is never republished. Looping restarts /clock at the start time (time jumps back).

``realtime_priority`` > 0 runs the publishing thread under SCHED_FIFO (root or
CAP_SYS_NICE; else it says so and runs normally), so a busy machine delays it less.

``wait_for_nodes``: start only once these nodes are in the graph and every one of
our publishers has matched all subscriptions the graph shows on its topic (so the
first messages are not lost to discovery), or after ``startup_timeout`` s.
``wait_for_topics``: also wait until the graph shows a publisher and a subscriber on each
of these topics (the links between the nodes a replay feeds, e.g. tracker -> controller,
which our own matches say nothing about).

    python -m lapcam_nodes.bag_player --ros-args -p bag:=/tmp/run1 -p rate:=1.0
"""
from __future__ import annotations

import logging
import os
import queue
import re
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosgraph_msgs.msg import Clock

from lapcam_nodes.common import OK, Health, declare, resolve_path, set_realtime_priority
from lapcam_nodes.msgtypes import get_message
from lapcam_nodes.topics import topic_pattern
from lapcam_nodes.bag import BagError, BagReader, installed_type_hash, schema_text
from lapcam_nodes.bag.schema import cdr_sizer, load_yaml, normalize_type_name

CLOCK_TOPIC = "/clock"
PREFETCH = 64  # messages read ahead (a 640x480 image is 0.9 MB)
MAX_DEPTH = 1000  # a latched topic's recorded depth is kept up to this (a damaged bag may say 2**63)


def playback_qos(offered_yaml: str) -> QoSProfile:
    """Recorded QoS (rosbag2 v8 ints or v9 names) -> a publisher profile.

    Best effort if any recorded publisher was; transient local (latched) only if all
    were, keeping the recorded depth (or 1) so late joiners get what they would have.
    """
    best_effort, latched, depth = False, None, 0
    try:
        profiles = load_yaml(offered_yaml) or []
    except Exception:  # YAMLError, RecursionError on a damaged bag's text
        profiles = []
    for pr in profiles if isinstance(profiles, list) else []:
        if not isinstance(pr, dict):
            continue
        rel, dur = str(pr.get("reliability", "")).lower(), str(pr.get("durability", "")).lower()
        best_effort |= rel in ("2", "best_effort")
        this_latched = dur in ("1", "transient_local")
        latched = this_latched if latched is None else (latched and this_latched)
        try:
            depth = max(depth, min(int(pr.get("depth", 0) or 0), MAX_DEPTH))
        except (TypeError, ValueError, OverflowError):
            pass
    latched = bool(latched)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=(depth or 1) if latched else 100,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def parse_remap(items: list[str]) -> dict[str, str]:
    out = {}
    for r in items:
        if not r:
            continue
        src, sep, dst = r.partition(":=")
        if not sep or not src.startswith("/") or not dst.startswith("/"):
            raise ValueError(f"remap {r!r} is not /from:=/to")
        out[src] = dst
    return out


_TYPE_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/(msg/)?[A-Za-z][A-Za-z0-9_]*$")


@dataclass
class PlayTopic:
    name: str
    out: str
    type: str
    cls: type
    qos: QoSProfile
    count: int
    sizer: Callable[[bytes], int] | None  # exact CDR length of the installed type


@dataclass
class BagPlan:
    """What the player will publish, decided before any publisher exists.

    Why apart from the node: every check on the bag's own records (names, types, type
    hashes, encodings, QoS) happens here, so a damaged bag ends in one BagError line or
    skipped topics with a warning each, and the bag fuzzer (offline/bag_fuzz.py) runs
    exactly this path without DDS.
    """

    reader: BagReader
    topics: dict[str, PlayTopic]
    t_first: int
    t_last: int
    warnings: list[str] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)  # messages not of their type

    def messages(self, start_ns: int | None = None, end_ns: int | None = None,
                 warn: Callable[[str], None] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """The bag's messages on the played topics; a payload that does not parse as its
        installed type (shorter than the schema needs) is skipped, never published."""
        for item in self.reader.messages(topics=list(self.topics), start_ns=start_ns, end_ns=end_ns):
            pt = self.topics[item[0]]
            if pt.sizer is not None:
                try:
                    ok = pt.sizer(item[3]) <= len(item[3])
                except (ValueError, IndexError, struct.error):
                    ok = False
                if not ok:
                    n = self.skipped[pt.name] = self.skipped.get(pt.name, 0) + 1
                    if n == 1 and warn is not None:
                        warn(f"{pt.name}: a message does not parse as {pt.type}; such messages are skipped")
                    continue
            yield item


def load_bag(bag: str, want: set[str] | None = None, exclude: list[re.Pattern] | None = None,
             remap: dict[str, str] | None = None) -> BagPlan:
    """Open ``bag`` and choose what to play; BagError (one line naming the bag) if nothing can be."""
    want, exclude, remap = want or set(), exclude or [], remap or {}
    reader = BagReader(bag)
    info = reader.topic_info()
    warnings = []
    unknown = want - set(info)
    if unknown:
        warnings.append(f"topics not in the bag: {sorted(unknown)}")
    topics: dict[str, PlayTopic] = {}
    skipped = 0
    for name, ti in sorted(info.items()):
        if (want and name not in want) or name == CLOCK_TOPIC or any(r.match(name) for r in exclude):
            continue
        out = remap.get(name, name)
        why = ""
        try:
            validate_full_topic_name(out)
        except Exception:  # rclpy's InvalidTopicNameException and friends
            why = f"{out!r} is not a valid topic name"
        if not why and ti.serialization_format != "cdr":
            why = f"serialization format {ti.serialization_format!r} is not cdr"
        if not why and not _TYPE_RE.match(ti.type):
            why = f"{ti.type!r} is not a ROS message type name"
        cls = None
        if not why:
            try:
                cls = get_message(ti.type)
            except LookupError:
                why = f"type {ti.type} is not installed here"
        if not why and ti.type_hash and installed_type_hash(ti.type) not in ("", ti.type_hash):
            why = f"the recorded {ti.type} is not the installed one (type hash differs)"
        if why:
            warnings.append(f"skipping {name!r}: {why}")
            skipped += 1
            continue
        try:
            sizer = cdr_sizer(normalize_type_name(ti.type), schema_text(ti.type))
        except BagError:  # no .msg file for an installed class: publish unchecked
            sizer = None
        topics[name] = PlayTopic(name, out, ti.type, cls, playback_qos(ti.offered_qos_profiles), ti.count, sizer)
    if not topics:
        raise BagError(f"{bag}: nothing to play (no topic left after filters"
                       f"{f'; {skipped} skipped, e.g. {warnings[-1]}' if skipped else ''})")
    t_first, t_last = reader.time_range()
    if t_first is None:
        raise BagError(f"{bag} has no messages")
    return BagPlan(reader, topics, t_first, t_last, warnings)


class BagPlayer(Node):
    def __init__(self):
        super().__init__("bag_player")
        p = declare(self, bag="", rate=1.0, start_offset=0.0, duration=0.0, loop=False, topics=[""],
                    exclude=[""], remap=[""], publish_clock=True, clock_rate=100.0,
                    wait_for_nodes=[""], wait_for_topics=[""], startup_timeout=30.0, ack_timeout=2.0,
                    realtime_priority=0)
        if not p["bag"]:
            raise ValueError("parameter 'bag' is required")
        if not p["rate"] > 0:
            raise ValueError("rate must be > 0")
        if p["start_offset"] < 0:
            raise ValueError("start_offset must be >= 0")
        if not p["clock_rate"] > 0:
            raise ValueError("clock_rate must be > 0")
        self.p = p
        try:
            plan = load_bag(str(resolve_path(p["bag"])), {t for t in p["topics"] if t},
                            [topic_pattern(x) for x in p["exclude"] if x], parse_remap(p["remap"]))
        except OSError as e:  # a bag folder that cannot be listed or read
            raise BagError(f"{p['bag']}: {e.strerror or e}") from None
        for w in plan.warnings:
            self.get_logger().warning(w)
        self.reader = plan.reader
        self.plan = plan
        self.pubs = {}
        self.counts: dict[str, int] = {}
        for name, pt in plan.topics.items():
            self.pubs[name] = self.create_publisher(pt.cls, pt.out, pt.qos)
            self.counts[name] = 0
            self.get_logger().info(f"{name}{' -> ' + pt.out if pt.out != name else ''} [{pt.type}] {pt.count} messages")
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10) if p["publish_clock"] else None
        self.lateness_ms: list[float] = []
        self.last_clock_ns: int | None = None
        self.stopped = False
        self.t_first, self.t_last = plan.t_first, plan.t_last
        self.get_logger().info(
            f"playing {p['bag']}: {len(self.pubs)} topics, {(self.t_last - self.t_first) * 1e-9:.2f} s at {p['rate']}x"
            f" from +{p['start_offset']:.2f} s{', looped' if p['loop'] else ''}"
            f"{', /clock' if self.clock_pub else ''}")

    # ---------------------------------------------------------------- start-up
    def _matched(self) -> bool:
        pubs = list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else [])
        for pub in pubs:
            graph = self.get_subscriptions_info_by_topic(pub.topic_name)
            if pub.get_subscription_count() < len(graph):
                return False
        return True

    def _linked(self) -> bool:
        return all(self.count_publishers(t) > 0 and self.count_subscribers(t) > 0
                   for t in self.p["wait_for_topics"] if t)

    def wait_for_nodes(self) -> None:
        want = {n.strip("/") for n in self.p["wait_for_nodes"] if n}
        if not want and not any(self.p["wait_for_topics"]):
            return
        deadline = time.monotonic() + self.p["startup_timeout"]
        ok_since = None
        while rclpy.ok() and not self.stopped:
            nodes = {n: ns for n, ns in self.get_node_names_and_namespaces() if n in want}
            names = set(nodes)
            # a node is there once it has subscribed to something (nodes that load models
            # first appear in the graph well before their subscriptions do)
            ready = (not (want - names) and self._matched() and self._linked()
                     and all(self.get_subscriber_names_and_types_by_node(n, ns) for n, ns in nodes.items()))
            now = time.monotonic()
            if ready:
                ok_since = ok_since or now
                if now - ok_since >= 0.2:  # the graph settles together with the matches
                    return
            else:
                ok_since = None
            if now > deadline:
                self.get_logger().warning(f"starting without {sorted(want - names)} (or unmatched subscriptions, "
                                          f"or unlinked topics) after {self.p['startup_timeout']:.0f} s")
                return
            rclpy.spin_once(self, timeout_sec=0.05)

    # ---------------------------------------------------------------- playback
    def _send_clock(self, bag_ns: int) -> None:
        # never backwards within a pass (a bag slightly out of time order)
        if self.clock_pub is not None and (self.last_clock_ns is None or bag_ns > self.last_clock_ns):
            self.clock_pub.publish(Clock(clock=_time(bag_ns)))
            self.last_clock_ns = bag_ns

    def _sleep_until(self, target: float) -> bool:
        """Sleep to ``target`` (monotonic s); False if asked to stop."""
        while not self.stopped and rclpy.ok():
            dt = target - time.monotonic()
            if dt <= 0:
                return True
            time.sleep(min(dt, 0.1))
        return False

    def _prefetch(self, out: queue.Queue, start_ns: int, end_ns: int | None, stop: threading.Event) -> None:
        """Reader thread: decompressing and parsing chunks (zstd and CRC release the GIL)
        overlaps with the waits, so a new chunk never delays a due message."""
        if self.p["realtime_priority"] > 0:  # only the publishing thread runs SCHED_FIFO
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        try:
            for item in self.plan.messages(start_ns, end_ns, warn=self.get_logger().warning):
                while not stop.is_set():
                    try:
                        out.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
        except BaseException as e:  # noqa: BLE001 - handed to the playing thread
            out.put(e)
            return
        out.put(None)

    def play_once(self) -> int:
        start_ns = self.t_first + int(round(self.p["start_offset"] * 1e9))
        end_ns = start_ns + int(round(self.p["duration"] * 1e9)) if self.p["duration"] > 0 else None
        rate = float(self.p["rate"])
        clock_step_ns = int(1e9 * rate / self.p["clock_rate"])  # bag ns per clock tick
        self.last_clock_ns = None
        q: queue.Queue = queue.Queue(maxsize=PREFETCH)
        stop = threading.Event()
        th = threading.Thread(target=self._prefetch, args=(q, start_ns, end_ns, stop), daemon=True)
        th.start()
        sent = 0
        try:
            item = q.get()
            wall0 = time.monotonic()  # the first message is in hand: time starts now
            next_clock_ns = start_ns
            while item is not None:
                if isinstance(item, BaseException):
                    raise item
                topic, _type, t_ns, data = item
                # /clock ticks strictly before this message's time
                while next_clock_ns < t_ns:
                    if not self._sleep_until(wall0 + (next_clock_ns - start_ns) * 1e-9 / rate):
                        return sent
                    self._send_clock(next_clock_ns)
                    next_clock_ns += clock_step_ns
                target = wall0 + (t_ns - start_ns) * 1e-9 / rate
                if not self._sleep_until(target):
                    return sent
                self._send_clock(t_ns)
                self.pubs[topic].publish(data)
                self.lateness_ms.append(1e3 * (time.monotonic() - target))
                self.counts[topic] += 1
                sent += 1
                if time.monotonic() - self._health_t >= 1.0:   # this loop does not spin: publish here
                    self._health_t = time.monotonic()
                    self.health.publish()
                item = q.get()
        finally:
            stop.set()
            th.join(timeout=5)
        return sent

    def report(self):
        late = self.lateness_ms[-1000:] or [0.0]
        return OK, f"playing: {sum(self.counts.values())} messages", dict(
            messages=sum(self.counts.values()), lateness_ms_p99=f"{np.percentile(late, 99):.2f}")

    def run(self) -> None:
        self.health = Health(self, self.report)
        self._health_t = time.monotonic()
        self.wait_for_nodes()
        if self.p["realtime_priority"] > 0:
            self.get_logger().info(f"publishing thread: {set_realtime_priority(self.p['realtime_priority'])}")
        loops = 0
        while rclpy.ok() and not self.stopped:
            t0 = time.monotonic()
            self.lateness_ms = []  # per pass (a long loop must not grow it forever)
            sent = self.play_once()
            loops += 1
            late = np.array(self.lateness_ms or [0.0])
            self.get_logger().info(
                f"pass {loops}: played {sent} messages in {time.monotonic() - t0:.2f} s; publish lateness "
                f"p50 {np.percentile(late, 50):.2f} ms, p99 {np.percentile(late, 99):.2f} ms, "
                f"max {late.max():.2f} ms")
            if not self.p["loop"] or sent == 0:
                break
        self.finish()

    def finish(self) -> None:
        """Let reliable subscribers acknowledge the tail before the writers go away."""
        timeout = Duration(seconds=float(self.p["ack_timeout"]))
        for topic, pub in self.pubs.items():
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                if not pub.wait_for_all_acked(timeout):
                    self.get_logger().warning(f"{topic}: not all messages acknowledged")
        self.get_logger().info("published " + ", ".join(f"{t}={n}" for t, n in self.counts.items()))


def main(args=None) -> int:
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None

    def _stop(*_):
        if node is not None:
            node.stopped = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    sys.setswitchinterval(0.0005)  # the reader thread must not hold the GIL past a due message
    # the bag reader reports damage it read past (skipped chunks, a cut) through logging
    logging.basicConfig(level=logging.WARNING, format="[WARN] [bag_player.reader]: %(message)s")
    try:
        node = BagPlayer()
        node.run()
    except (BagError, ValueError) as e:
        print(f"error: {(str(e).splitlines() or [type(e).__name__])[0]}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
