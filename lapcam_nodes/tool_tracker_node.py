"""tool_tracker: instrument-tip pixel, confidence and visibility from each image.

Wraps lapcam_nodes.core.tool_tracker.ToolTipTracker. The observation carries the
image's stamp, so the controller can tell a fresh tip on a stale image. Frames
that fail validation are logged and produce no observation (the controller then
holds once its tool timeout passes).
"""
from __future__ import annotations

import math

from rclpy.node import Node
from sensor_msgs.msg import Image

from lapcam_msgs.msg import ToolObservation
from lapcam_nodes import topics
from lapcam_nodes.common import SENSOR_QOS, declare, run, stamp_to_sec
from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams
from lapcam_nodes.image_codec import image_to_rgb


class ToolTrackerNode(Node):
    def __init__(self):
        super().__init__("tool_tracker")
        p = declare(self, image_topic=topics.IMAGE, tool_topic=topics.TOOL_TIP)
        self.tracker = ToolTipTracker(TrackerParams())
        self.pub = self.create_publisher(ToolObservation, p["tool_topic"], SENSOR_QOS)
        self.create_subscription(Image, p["image_topic"], self.on_image, SENSOR_QOS)

    def on_image(self, msg: Image):
        try:
            rgb = image_to_rgb(msg)
            det = self.tracker.update(rgb, stamp_to_sec(msg.header.stamp))
        except ValueError as e:
            self.get_logger().warning(f"frame rejected: {e}", throttle_duration_sec=1.0)
            return
        out = ToolObservation()
        out.header = msg.header
        out.visible = bool(det.visible)
        out.u = float(det.u) if det.visible else math.nan
        out.v = float(det.v) if det.visible else math.nan
        out.confidence = float(det.confidence)
        out.depth = math.nan
        out.method = "classical"
        self.pub.publish(out)


def main(args=None):
    return run(ToolTrackerNode, args)


if __name__ == "__main__":
    main()
