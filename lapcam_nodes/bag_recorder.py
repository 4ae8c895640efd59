"""bag_recorder: record topics to a rosbag2-compatible MCAP bag, bytes straight from DDS.

Subscriptions are raw (serialized CDR, no deserialize/serialize), matched to each
publisher's reliability so best-effort camera topics are received. New topics are
picked up as they appear. SIGINT/SIGTERM close the bag cleanly; after a hard kill
the bag holds everything up to the last flushed chunk (about one second) and
`python -m offline.bag.cli recover BAG OUT` makes it whole.

    python -m lapcam_nodes.bag_recorder --ros-args -p output:=/tmp/run1 -p topics:="['all']"
"""
from __future__ import annotations

import re

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from lapcam_nodes.msgtypes import get_message

from lapcam_nodes.common import declare, run
from offline.bag import BagWriter
from offline.bag.writer import qos_from_rclpy


class BagRecorder(Node):
    def __init__(self):
        super().__init__("bag_recorder")
        p = declare(self, output="", topics=["all"], exclude=["/rosout", "/parameter_events"],
                    compression="zstd", discovery_period=0.25, queue_depth=1000)
        if not p["output"]:
            raise ValueError("parameter 'output' (bag folder to create) is required")
        self.want_all = "all" in p["topics"]
        self.want = set(p["topics"]) - {"all"}
        self.exclude = [re.compile(x if any(c in x for c in "*[]()^$") else re.escape(x) + "$")
                        for x in p["exclude"]]
        self.depth = int(p["queue_depth"])
        self.writer = BagWriter(p["output"], compression=p["compression"])
        self.counts: dict[str, int] = {}
        self.subs = {}
        self.discover()
        # Wall-clock timers: on simulated time nothing would fire before the first /clock.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["discovery_period"], self.discover, clock=steady)
        self.create_timer(1.0, self.writer.flush, clock=steady)
        self.get_logger().info(f"recording {'all topics' if self.want_all else sorted(self.want)} "
                               f"to {p['output']}")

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
            self.writer.add_topic(topic, type_name, [qos_from_rclpy(q) for q in offered])
            self.counts[topic] = 0
            self.subs[topic] = self.create_subscription(
                msg_type, topic, lambda data, t=topic: self.on_message(t, data), qos, raw=True)
            self.get_logger().info(f"recording {topic} [{type_name}]")

    def on_message(self, topic: str, data: bytes):
        self.writer.write(topic, data, self.get_clock().now().nanoseconds)
        self.counts[topic] += 1

    def close(self):
        self.writer.close()
        total = sum(self.counts.values())
        self.get_logger().info(f"closed bag: {total} messages " +
                               ", ".join(f"{t}={n}" for t, n in sorted(self.counts.items())))


def main(args=None):
    return run(BagRecorder, args)


if __name__ == "__main__":
    main()
