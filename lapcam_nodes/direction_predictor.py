"""direction_predictor: the strategy-supervised direction predictor at 10 Hz (paper Section III-E).

Wraps lapcam_nodes.core.predictor.Predictor. The image callback only keeps the newest
frame (no decoding, no queue: the subscription's depth is 1 and a frame not used before
the next one arrives is counted as dropped); a timer at ``rate_hz`` runs the model on it
and publishes a DirectionCommand (du, dv, dz, strategy id and name, per-axis
probabilities, source=predictor, ttl) on /lapcam/direction. The surgeon's last voice text
(std_msgs/String, younger than ``voice_text_ttl``) is the optional language input of a
vision-language model.

Bad input never moves the arm and never stops the node: no image yet, a stale image, an
image that does not decode (encoding, size), a black or saturated frame, a model file that
is missing, does not load or belongs to another knowledge base -> hold (0, 0, 0) with
uniform probabilities and strategy id 255, and the reason in the log (throttled) and on
/diagnostics. A model that failed to load is retried every ``reload_s``.
Health on /diagnostics: rate, inference latency p50/p99 (window and since start),
frame age, holds and their last reason, dropped frames.
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import String

from lapcam_msgs.msg import DirectionCommand
from lapcam_nodes import topics
from lapcam_nodes.common import (OK, RELIABLE_QOS, SENSOR_QOS, WARN, Health, RateMeter, declare, resolve_path, run)
from lapcam_nodes.core.predictor.inference import Prediction, Predictor, PredictorSettings
from lapcam_nodes.image_codec import image_to_rgb

_S = PredictorSettings()
#: Parameters and their defaults (config/predictor.yaml documents each; a test keeps both in step).
DEFAULTS = dict(image_topic=topics.IMAGE, direction_topic=topics.DIRECTION, voice_topic=topics.VOICE_TEXT,
                model_path=_S.model_path, knowledge_base=_S.knowledge_base, quantize=_S.quantize, threads=_S.threads,
                min_axis_prob=_S.min_axis_prob, black_level=_S.black_level, saturated_share=_S.saturated_share,
                rate_hz=10.0, stale_after_s=0.5, ttl=0.3, voice_text_ttl=5.0, reload_s=5.0)


class DirectionPredictorNode(Node):
    def __init__(self):
        super().__init__("direction_predictor")
        p = declare(self, **DEFAULTS)
        self.p = p
        kb = p["knowledge_base"]
        self.settings = PredictorSettings(
            model_path=str(resolve_path(p["model_path"])), knowledge_base=str(resolve_path(kb)) if kb else "",
            quantize=p["quantize"], threads=p["threads"], min_axis_prob=p["min_axis_prob"],
            black_level=p["black_level"], saturated_share=p["saturated_share"])
        self.predictor = Predictor(self.settings)
        self._load_t = time.monotonic()
        if self.predictor.error:
            self.get_logger().error(f"{self.predictor.error}; publishing hold")
        else:
            self.get_logger().info(f"model {self.settings.model_path} ({self.predictor.info['config']['backbone']}, "
                                   f"{len(self.predictor.strategies)} strategies, quantize {self.settings.quantize})")
        self.pub = self.create_publisher(DirectionCommand, p["direction_topic"], RELIABLE_QOS)
        self.create_subscription(Image, p["image_topic"], self.on_image, SENSOR_QOS)
        self.create_subscription(String, p["voice_topic"], self.on_voice, RELIABLE_QOS)
        self.frame: Image | None = None
        self.frame_t = -1.0          # monotonic arrival of the newest frame
        self.frame_used = True
        self.voice: tuple[str, float] | None = None
        self.last: Prediction | None = None
        self.runs, self.all_lat = RateMeter(), deque(maxlen=20000)
        self.holds, self.dropped, self.frames_in, self.hold_reason = 0, 0, 0, ""
        self.strategy = ""
        self.create_timer(1.0 / p["rate_hz"], self.tick)
        Health(self, self.report)

    # ------------------------------------------------------------------ input
    def on_image(self, msg: Image) -> None:
        if not self.frame_used:
            self.dropped += 1        # newer frame replaces one never used: no queue builds up
        self.frame, self.frame_t, self.frame_used = msg, time.monotonic(), False
        self.frames_in += 1

    def on_voice(self, msg: String) -> None:
        self.voice = (msg.data, time.monotonic())

    # ------------------------------------------------------------------ 10 Hz
    def tick(self) -> None:
        now = time.monotonic()
        if self.predictor.model is None and now - self._load_t > self.p["reload_s"]:
            self._load_t = now
            if self.predictor.load():
                self.get_logger().info(f"model {self.settings.model_path} loaded")
        if self.frame is None:
            return self.publish(Prediction.hold("no image yet"), None)
        age = now - self.frame_t
        if age > self.p["stale_after_s"]:
            return self.publish(Prediction.hold(f"image stale ({age:.1f} s old)"), self.frame)
        if self.frame_used and self.last is not None:       # no new frame since the last run: same answer
            return self.publish(self.last, self.frame, count=False)
        msg, self.frame_used = self.frame, True
        try:
            rgb = image_to_rgb(msg)
        except ValueError as e:
            return self.publish(Prediction.hold(f"bad image: {e}"), msg)
        text = None
        if self.voice is not None and now - self.voice[1] <= self.p["voice_text_ttl"]:
            text = self.voice[0]
        pred = self.predictor.predict(rgb, text)
        if pred.ok:
            self.runs.tick(pred.latency_ms)
            self.all_lat.append(pred.latency_ms)
        self.last = pred
        self.publish(pred, msg)

    def publish(self, pred: Prediction, img: Image | None, count: bool = True) -> None:
        out = DirectionCommand()
        if img is not None:
            out.header = img.header
        else:
            out.header.stamp = self.get_clock().now().to_msg()
        out.du, out.dv, out.dz = int(pred.du), int(pred.dv), int(pred.dz)
        out.strategy_id = int(pred.strategy_id)
        out.strategy_name = pred.strategy_name
        out.prob_u, out.prob_v, out.prob_z = ([float(x) for x in p] for p in (pred.prob_u, pred.prob_v, pred.prob_z))
        out.source = DirectionCommand.SOURCE_PREDICTOR
        out.ttl = float(self.p["ttl"])
        self.pub.publish(out)
        if not pred.ok and count:
            self.holds += 1
            if pred.reason != self.hold_reason:
                self.get_logger().warning(f"hold: {pred.reason}")
            else:
                self.get_logger().warning(f"hold: {pred.reason}", throttle_duration_sec=5.0)
        self.hold_reason = pred.reason if not pred.ok else ""
        self.strategy = pred.strategy_name

    # ------------------------------------------------------------------ health
    def report(self):
        lat = np.array(self.all_lat, float)
        pct = (lambda q: f"{np.percentile(lat, q):.2f}" if len(lat) else "nan")
        level = OK if (self.predictor.model is not None and not self.hold_reason) else WARN
        msg = (f"holding: {self.hold_reason}" if self.hold_reason else
               f"{self.runs.rate():.1f} predictions/s, strategy {self.strategy or '-'}")
        return level, msg, dict(
            rate_hz=f"{self.runs.rate():.1f}", latency_ms_p50=f"{self.runs.latency_ms(50):.2f}",
            latency_ms_p99=f"{self.runs.latency_ms(99):.2f}", latency_ms_p50_all=pct(50),
            latency_ms_p99_all=pct(99), predictions=len(lat), holds=self.holds, hold_reason=self.hold_reason,
            frames_in=self.frames_in, dropped_frames=self.dropped,
            model=self.settings.model_path if self.predictor.model is not None else f"none ({self.predictor.error})",
            quantize=self.settings.quantize, strategy=self.strategy)


def main(args=None):
    return run(DirectionPredictorNode, args)


if __name__ == "__main__":
    main()
