"""tool_tracker: instrument-tip pixel, confidence and visibility from each image.

Wraps lapcam_nodes.core.tool_tracker.ToolTipTracker. The observation carries the
image's header (stamp and frame), and the controller judges its freshness by that stamp:
a tip found in a frame that waited in a queue is as old as the frame. Frames that fail
validation are logged and produce
no observation (the controller then holds once its tool timeout passes). Health on
/diagnostics: frame rate, tracking latency, share of frames with the tip visible.
"""
from __future__ import annotations

import math
import time

from rclpy.node import Node
from sensor_msgs.msg import Image

from lapcam_msgs.msg import Instrument, InstrumentArray, ToolObservation
from lapcam_nodes import topics
from lapcam_nodes.common import OK, SENSOR_QOS, WARN, Health, RateMeter, declare, declare_params, run, stamp_to_sec
from lapcam_nodes.core.instruments import InstrumentParams, InstrumentTracker
from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams
from lapcam_nodes.image_codec import image_to_rgb


class ToolTrackerNode(Node):
    def __init__(self):
        super().__init__("tool_tracker")
        p = declare(self, image_topic=topics.IMAGE, tool_topic=topics.TOOL_TIP, instruments_topic=topics.INSTRUMENTS)
        self.tracker = ToolTipTracker(declare_params(self, TrackerParams, "tracker."))
        self.instruments = InstrumentTracker(declare_params(self, InstrumentParams, "instruments."))
        self.pub = self.create_publisher(ToolObservation, p["tool_topic"], SENSOR_QOS)
        self.inst_pub = self.create_publisher(InstrumentArray, p["instruments_topic"], SENSOR_QOS)
        self.create_subscription(Image, p["image_topic"], self.on_image, SENSOR_QOS)
        self.frames, self.visible, self.rejected = RateMeter(), RateMeter(), 0
        Health(self, self.report)

    def report(self):
        rate, vis = self.frames.rate(), self.visible.rate()
        share = vis / rate if rate > 0 else 0.0
        return ((OK if rate > 0 else WARN), f"{rate:.1f} frames/s, tip visible in {100 * share:.0f} %",
                dict(rate_hz=f"{rate:.1f}", latency_ms_p50=f"{self.frames.latency_ms(50):.1f}",
                     latency_ms_p99=f"{self.frames.latency_ms(99):.1f}", visible_share=f"{share:.2f}",
                     rejected=self.rejected))

    def on_image(self, msg: Image):
        t0 = time.perf_counter()
        try:
            rgb = image_to_rgb(msg)
            t = stamp_to_sec(msg.header.stamp)
            det = self.tracker.update(rgb, t)
            tools = self.instruments.update(t, self.tracker.last_candidates, rgb.shape[1])
        except ValueError as e:
            self.rejected += 1
            self.get_logger().warning(f"frame rejected: {e}", throttle_duration_sec=1.0)
            return
        self.frames.tick(1e3 * (time.perf_counter() - t0))
        if det.visible:
            self.visible.tick()
        out = ToolObservation()
        out.header = msg.header
        out.visible = bool(det.visible)
        out.u = float(det.u) if det.visible else math.nan
        out.v = float(det.v) if det.visible else math.nan
        out.confidence = float(det.confidence)
        out.depth = math.nan
        out.method = "classical"
        self.pub.publish(out)
        arr = InstrumentArray(header=msg.header)
        arr.instruments = [Instrument(id=i.id, visible=i.visible, u=i.u, v=i.v, confidence=i.confidence,
                                      entry_u=i.entry_uv[0] if i.entry_uv else math.nan,
                                      entry_v=i.entry_uv[1] if i.entry_uv else math.nan) for i in tools]
        self.inst_pub.publish(arr)


def main(args=None):
    return run(ToolTrackerNode, args)


if __name__ == "__main__":
    main()
