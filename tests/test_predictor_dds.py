"""direction_predictor as a real process over DDS: it predicts at about 10 Hz on the newest
frame and reports its latency on /diagnostics; on a black frame, an image it cannot decode,
a camera that stopped, or a model file it cannot use, it publishes hold with no confidence,
says why, and keeps running. Every wait is for the state checked, never a fixed sleep."""
from __future__ import annotations

import os
import time

import numpy as np
import pytest
import torch

from dds_utils import NodeProcess, wait_until

pytestmark = [pytest.mark.dds, pytest.mark.timeout(180)]
NAMES = ["hold", "track_left", "track_right"]


@pytest.fixture
def model_file(tmp_path):
    from lapcam_nodes.core.predictor import ModelConfig, build_model, save_model_file

    torch.manual_seed(0)
    m = build_model(ModelConfig(backbone="cnn", n_strategies=3, image_size=(48, 64))).eval()
    return save_model_file(tmp_path / "model.pt", m, NAMES, {"kb_hash": "test"})


class Camera:
    """A test participant: publishes frames, collects DirectionCommands and diagnostics."""

    def __init__(self, ros_context):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from sensor_msgs.msg import Image

        from lapcam_msgs.msg import DirectionCommand
        from lapcam_nodes import topics
        from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS

        ctx, self.ex = ros_context
        self.node = Node("test_camera", context=ctx)
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(Image, topics.IMAGE, SENSOR_QOS)
        self.cmds: list = []
        self.diags: list = []
        self.node.create_subscription(DirectionCommand, topics.DIRECTION,
                                      lambda m: self.cmds.append((time.monotonic(), m)), RELIABLE_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 50)
        self.frame: np.ndarray | None = None
        self.encoding = "rgb8"
        self.node.create_timer(1 / 30, self._tick)

    def _tick(self):
        from lapcam_nodes.image_codec import rgb_to_image

        if self.frame is None:
            return
        msg = rgb_to_image(self.frame, self.node.get_clock().now().to_msg(), "camera_optical")
        msg.encoding = self.encoding
        self.pub.publish(msg)

    def diag(self) -> dict:
        from lapcam_nodes.common import diagnostic_values

        for d in reversed(self.diags):
            v = diagnostic_values(d, "/direction_predictor")
            if v is not None:
                return v
        return {}

    def wait_cmd(self, pred, timeout, what):
        start = len(self.cmds)
        wait_until(self.node, self.ex, lambda: any(pred(m) for _, m in self.cmds[start:]), timeout, what)
        return next(m for _, m in self.cmds[start:] if pred(m))

    def close(self):
        self.ex.remove_node(self.node)
        self.node.destroy_node()


def _tissue(seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal(120, 15, (120, 160, 3)), 0, 255).astype(np.uint8)
    img[40:60, 70:90] = 240
    return img


def _is_hold(m) -> bool:
    return (m.du, m.dv, m.dz) == (0, 0, 0) and m.strategy_id == 255 and max(m.prob_u) < 0.34


def test_predicts_at_10_hz_then_holds_on_bad_input_and_a_stopped_camera(tmp_path, ros_context, model_file):
    node = NodeProcess.module("lapcam_nodes.direction_predictor",
                              ["--params-file", "config/predictor.yaml", "-p", f"model_path:={model_file}"],
                              dict(os.environ), tmp_path, "predictor")
    cam = Camera(ros_context)
    try:
        m = cam.wait_cmd(lambda m: True, 60, f"a first command (log: {node.log()[-1500:]})")
        assert _is_hold(m), "no image yet: hold"
        wait_until(cam.node, cam.ex, lambda: cam.diag().get("hold_reason") == "no image yet", 20,
                   "diagnostics naming the missing image")
        cam.frame = _tissue()
        m = cam.wait_cmd(lambda m: m.strategy_id != 255, 30, "a prediction")
        assert m.source == "predictor" and m.strategy_name in NAMES and m.ttl == pytest.approx(0.3)
        assert sum(m.prob_u) == pytest.approx(1.0, abs=1e-4) and m.du in (-1, 0, 1)
        # rate: about 10 Hz, never the camera's 30 Hz (no queue, newest frame only)
        t0 = len(cam.cmds)
        wait_until(cam.node, cam.ex, lambda: cam.cmds[-1][0] - cam.cmds[t0][0] > 3.0 if len(cam.cmds) > t0 else False,
                   30, "3 s of commands")
        stamps = [t for t, _ in cam.cmds[t0:]]
        rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        assert 4.0 < rate < 12.0, rate
        wait_until(cam.node, cam.ex, lambda: int(cam.diag().get("predictions", "0")) > 10, 20, "latency on /diagnostics")
        d = cam.diag()
        assert 0 < float(d["latency_ms_p50_all"]) <= float(d["latency_ms_p99_all"]) < 1000
        assert int(d["dropped_frames"]) > 0, "30 Hz in, 10 Hz used: the frames in between are dropped"

        cam.frame = np.zeros((120, 160, 3), np.uint8)
        cam.wait_cmd(_is_hold, 20, "hold on a black frame")
        wait_until(cam.node, cam.ex, lambda: "black frame" in cam.diag().get("hold_reason", ""), 20, "the reason")
        cam.frame, cam.encoding = _tissue(), "32FC1"
        cam.wait_cmd(_is_hold, 20, "hold on an undecodable image")
        wait_until(cam.node, cam.ex, lambda: "unsupported image encoding" in cam.diag().get("hold_reason", ""), 20,
                   "the encoding named")
        cam.encoding = "rgb8"
        cam.wait_cmd(lambda m: m.strategy_id != 255, 20, "predictions again on good frames")
        cam.frame = None                     # the camera stops
        cam.wait_cmd(_is_hold, 20, "hold on a stale image")
        wait_until(cam.node, cam.ex, lambda: "stale" in cam.diag().get("hold_reason", ""), 20, "stale reason")
        assert node.alive()
        assert "hold: black frame" in node.log()
    finally:
        cam.close()
        assert node.stop() == 0, node.log()[-2000:]


def test_unusable_model_file_means_hold_with_the_reason_and_the_node_keeps_running(tmp_path, ros_context):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"definitely not a model")
    node = NodeProcess.module("lapcam_nodes.direction_predictor",
                              ["--params-file", "config/predictor.yaml", "-p", f"model_path:={bad}",
                               "-p", "reload_s:=0.5"], dict(os.environ), tmp_path, "predictor")
    cam = Camera(ros_context)
    try:
        cam.frame = _tissue()
        cam.wait_cmd(_is_hold, 60, f"hold (log: {node.log()[-1500:]})")
        wait_until(cam.node, cam.ex, lambda: cam.diag().get("hold_reason", "").startswith("model not loaded"), 30,
                   "the reason on /diagnostics")
        n = len(cam.cmds)
        wait_until(cam.node, cam.ex, lambda: len(cam.cmds) > n + 10, 20, "holds keep coming")
        assert all(_is_hold(m) for _, m in cam.cmds[n:])
        assert node.alive() and "model not loaded" in node.log()
    finally:
        cam.close()
        assert node.stop() == 0, node.log()[-2000:]
