"""Publish one voice command as text and print the answer (used by scripts/say.sh)."""
from __future__ import annotations

import sys
import time

import rclpy
from std_msgs.msg import String

from lapcam_nodes import topics
from lapcam_nodes.common import RELIABLE_QOS


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print('usage: scripts/say.sh "closer"', file=sys.stderr)
        return 2
    text = " ".join(argv)
    rclpy.init()
    node = rclpy.create_node("say")
    answers: list[str] = []
    pub = node.create_publisher(String, topics.VOICE_TEXT, RELIABLE_QOS)
    node.create_subscription(String, topics.VOICE_FEEDBACK, lambda m: answers.append(m.data), RELIABLE_QOS)
    try:
        # wait for both directions: the node hears the text, and its answer reaches us (publishing
        # before the feedback subscription has matched loses the answer)
        deadline = time.monotonic() + 5.0
        while ((pub.get_subscription_count() == 0 or node.count_publishers(topics.VOICE_FEEDBACK) == 0)
               and time.monotonic() < deadline):
            rclpy.spin_once(node, timeout_sec=0.05)
        if pub.get_subscription_count() == 0:
            print("error: no speech_override node is listening", file=sys.stderr)
            return 1
        pub.publish(String(data=text))
        deadline = time.monotonic() + 3.0
        while not answers and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        print(answers[0] if answers else "no answer from speech_override")
        return 0 if answers and answers[0].startswith("ok") else 1
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
