"""bag_player: republish a bag with its original timing, and drive /clock from it.

Messages go out as the recorded CDR bytes (no decode), with each topic's recorded
QoS, at ``rate`` times the recorded speed, from ``start_offset`` seconds into the
bag, optionally looped, filtered (``topics``) and remapped (``remap: ["/a:=/b"]``).
With ``publish_clock`` it publishes /clock from the bag's timeline, so nodes started
with use_sim_time follow the bag (that is how recorded runs are replayed through
the stack: scripts/replay.sh).

    python -m lapcam_nodes.bag_player --ros-args -p bag:=/tmp/run1 -p rate:=1.0
"""
from __future__ import annotations

import signal
import sys
import time

import numpy as np
import rclpy
import yaml
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from lapcam_nodes.msgtypes import get_message

from lapcam_nodes.common import declare, resolve_path
from offline.bag import BagError, BagReader


def _qos(offered_yaml: str) -> QoSProfile:
    """Recorded QoS (rosbag2 v8 ints or v9 names) -> a publisher profile."""
    best_effort = latched = False
    try:
        profiles = yaml.safe_load(offered_yaml) or []
    except yaml.YAMLError:
        profiles = []
    for pr in profiles if isinstance(profiles, list) else []:
        rel, dur = str(pr.get("reliability", "")).lower(), str(pr.get("durability", "")).lower()
        best_effort |= rel in ("2", "best_effort")
        latched |= dur in ("1", "transient_local")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class BagPlayer(Node):
    def __init__(self):
        super().__init__("bag_player")
        p = declare(self, bag="", rate=1.0, start_offset=0.0, loop=False, topics=[""], remap=[""],
                    publish_clock=True, clock_rate=100.0, wait_for_nodes=[""], startup_timeout=30.0)
        if not p["bag"]:
            raise ValueError("parameter 'bag' is required")
        if not p["rate"] > 0:
            raise ValueError("rate must be > 0")
        self.p = p
        self.reader = BagReader(str(resolve_path(p["bag"])))
        want = {t for t in p["topics"] if t}
        remap = dict(r.split(":=", 1) for r in p["remap"] if r)
        info = self.reader.topic_info()
        self.pubs = {}
        for name, ti in info.items():
            if (want and name not in want) or name == "/clock":
                continue
            try:
                cls = get_message(ti.type)
            except LookupError:
                self.get_logger().warning(f"skipping {name}: type {ti.type} is not installed here")
                continue
            self.pubs[name] = self.create_publisher(cls, remap.get(name, name), _qos(ti.offered_qos_profiles))
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if p["publish_clock"] else None
        self.lateness_ms: list[float] = []
        self.get_logger().info(f"playing {p['bag']}: {len(self.pubs)} topics at {p['rate']}x")

    def _wait_for_nodes(self):
        want = {n.lstrip("/") for n in self.p["wait_for_nodes"] if n}
        deadline = time.monotonic() + self.p["startup_timeout"]
        while want - set(self.get_node_names()) and time.monotonic() < deadline and rclpy.ok():
            rclpy.spin_once(self, timeout_sec=0.1)
        if want:
            time.sleep(0.5)

    def _clock(self, bag_ns: int):
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=_time(bag_ns)))

    def play_once(self) -> int:
        t_first, _ = self.reader.time_range()
        if t_first is None:
            raise BagError(f"{self.p['bag']} has no messages")
        start_ns = t_first + int(self.p["start_offset"] * 1e9)
        rate = float(self.p["rate"])
        clock_dt = 1.0 / self.p["clock_rate"]
        wall0 = time.monotonic()
        next_clock = wall0
        sent = 0
        for topic, _type, t_ns, data in self.reader.messages(topics=list(self.pubs), start_ns=start_ns):
            target = wall0 + (t_ns - start_ns) * 1e-9 / rate
            while rclpy.ok():
                now = time.monotonic()
                if now >= next_clock and next_clock < target:
                    self._clock(start_ns + int((next_clock - wall0) * rate * 1e9))
                    next_clock += clock_dt
                    continue
                wake = min(target, next_clock)
                if wake - now > 0.002:
                    time.sleep(wake - now - 0.001)
                elif now >= target:
                    break
            if not rclpy.ok():
                break
            self._clock(t_ns)
            self.pubs[topic].publish(data)
            self.lateness_ms.append(1e3 * (time.monotonic() - target))
            sent += 1
        return sent

    def run(self):
        self._wait_for_nodes()
        while rclpy.ok():
            sent = self.play_once()
            late = np.array(self.lateness_ms or [0.0])
            self.get_logger().info(f"played {sent} messages; publish lateness p50 {np.percentile(late, 50):.2f} ms,"
                                   f" p99 {np.percentile(late, 99):.2f} ms")
            if not self.p["loop"]:
                break


def main(args=None):
    rclpy.init(args=args if args is not None else sys.argv)
    try:
        node = BagPlayer()
    except (BagError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        rclpy.shutdown()
        return 2
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        node.run()
    except KeyboardInterrupt:
        pass
    except BagError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
