"""lens_cleaning_supervisor as a process over DDS: real laparoscopic frames in, view quality
out at camera rate; a blob stuck on the lens starts the withdrawal; a frame of the wrong
encoding is rejected without a crash."""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from dds_utils import NodeProcess, wait_until

pytestmark = [pytest.mark.dds, pytest.mark.timeout(180)]


def test_contamination_starts_withdrawal(tmp_path, ros_context, realdata):
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.node import Node
    from sensor_msgs.msg import Image, JointState

    from lapcam_msgs.msg import CleaningState, ViewQuality
    from lapcam_nodes import topics
    from lapcam_nodes.common import LATCHED_QOS, SENSOR_QOS
    from lapcam_nodes.image_codec import rgb_to_image

    sup = NodeProcess.module("lapcam_nodes.lens_cleaning_supervisor",
                             ["--params-file", "config/robot.yaml", "--params-file", "config/supervisor.yaml"],
                             dict(os.environ), tmp_path, "supervisor")
    try:
        ctx, ex = ros_context
        node = Node("camera_and_arm", context=ctx)
        ex.add_node(node)
        img_pub = node.create_publisher(Image, topics.IMAGE, SENSOR_QOS)
        js_pub = node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        quality, states = [], []
        node.create_subscription(ViewQuality, topics.VIEW_QUALITY, quality.append, SENSOR_QOS)
        node.create_subscription(CleaningState, topics.CLEANING_STATE, states.append, LATCHED_QOS)
        cap = cv2.VideoCapture(str(realdata / "cholec_smoke_1000f_256px.mp4"))
        frames = []
        for _ in range(300):
            ok, bgr = cap.read()
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        cap.release()
        q0 = yaml.safe_load(Path("config/robot.yaml").read_text())["/**"]["ros__parameters"]["initial_joint_positions"]
        k = {"i": 0, "blob": False}
        blob = np.zeros((256, 256), bool)
        cv2.circle(blob.view(np.uint8), (90, 150), 60, 1, -1)

        def tick():
            rgb = frames[k["i"] % len(frames)].copy()
            if k["blob"]:
                rgb[blob] = (150, 20, 25)
            stamp = node.get_clock().now().to_msg()
            img_pub.publish(rgb_to_image(rgb, stamp, "camera_optical"))
            js = JointState(name=[f"joint{i}" for i in range(1, 8)], position=q0)
            js.header.stamp = stamp
            js_pub.publish(js)
            k["i"] += 1

        node.create_timer(1 / 30, tick)
        # play the controller's health report: the supervisor publishes no state before it has heard it
        diag_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        diag = DiagnosticArray(status=[DiagnosticStatus(name="/ibvs_rcm_controller", values=[
            KeyValue(key="cleaning_state", value="0"), KeyValue(key="voice_stop", value="False")])])
        node.create_timer(0.5, lambda: diag_pub.publish(diag))
        wait_until(node, ex, lambda: len(quality) >= 60, 60, f"view quality (log: {sup.log()[-1500:]})")
        assert all(np.isfinite([q.focus, q.contrast, q.contamination]).all() for q in quality)
        wait_until(node, ex, lambda: states and states[-1].state == CleaningState.IDLE, 20, "IDLE published")

        bad = Image(height=4, width=4, encoding="yuv422", step=8, data=bytes(32))
        bad_timer = node.create_timer(0.5, lambda: img_pub.publish(bad))   # best effort: may be dropped once
        wait_until(node, ex, lambda: "frame rejected: unsupported image encoding" in sup.log(), 20,
                   "the rejection of a yuv422 frame")
        bad_timer.cancel()

        k["blob"] = True
        wait_until(node, ex, lambda: quality[-1].level == ViewQuality.LEVEL_CONTAMINATED, 20,
                   "contamination detected")
        wait_until(node, ex, lambda: states[-1].state == CleaningState.RETRACTING, 20, "withdrawal")
        assert states[-1].lambda_target == pytest.approx(0.75)  # config/supervisor.yaml
        assert sup.alive()
    finally:
        sup.stop()
