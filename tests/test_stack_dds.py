"""The node set over real DDS: the sim stack follows the tool on simulated time, and
camera_stream serves a real video file and rejects frames that do not fit its config."""
from __future__ import annotations

import os
import time

import numpy as np
import pytest

from dds_utils import NodeProcess, wait_until

pytestmark = [pytest.mark.dds]

SMALL = ["--params-file", "config/camera.yaml", "-p", "width:=320", "-p", "height:=240"]
ROBOT = ["--params-file", "config/robot.yaml"]
SIMT = ["-p", "use_sim_time:=true"]


@pytest.fixture
def procs(tmp_path):
    started: list[NodeProcess] = []

    def start(module, args, name):
        p = NodeProcess.module(module, args, dict(os.environ), tmp_path, name)
        started.append(p)
        return p

    yield start
    for p in reversed(started):
        p.stop()


def run_sim_stack(procs, ros_context, seconds: float, controller_args=(), sim_args=()):
    """camera_stream, tool_tracker and the controller on sim time, then the sim for ``seconds``
    to its end; returns (node, executor, controller, truth, status, instruments) as received."""
    from rclpy.node import Node

    from lapcam_msgs.msg import ControllerStatus, InstrumentArray, SimTruth
    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS, TRUTH_QOS

    ctx, ex = ros_context
    node = Node("observer", context=ctx)
    ex.add_node(node)
    truth, status, instruments = [], [], []
    node.create_subscription(SimTruth, topics.SIM_TRUTH, truth.append, TRUTH_QOS)
    node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, status.append, RELIABLE_QOS)
    node.create_subscription(InstrumentArray, topics.INSTRUMENTS, instruments.append, SENSOR_QOS)
    procs("lapcam_nodes.camera_stream", SMALL + SIMT + ["-p", "source:=topic"], "camera_stream")
    procs("lapcam_nodes.tool_tracker_node", SIMT, "tool_tracker")
    ctl = procs("lapcam_nodes.ibvs_rcm_controller",
                ROBOT + SMALL + ["--params-file", "config/controller.yaml", *controller_args] + SIMT, "controller")
    sim = procs("sim.sim_node", ROBOT + SMALL + ["--params-file", "config/sim.yaml", "-p", f"duration:={seconds}",
                *sim_args,
                "-p", "wait_for_nodes:=['camera_stream', 'tool_tracker', 'ibvs_rcm_controller', 'observer']"],
                "sim")
    wait_until(node, ex, lambda: not sim.alive(), 200 + 2 * seconds, f"the sim to finish (log: {sim.log()[-1500:]})")
    assert sim.proc.returncode == 0, sim.log()[-2000:]
    return node, ex, ctl, truth, status, instruments


@pytest.mark.timeout(240)
def test_sim_stack_tracks_on_sim_time(procs, ros_context):
    from lapcam_msgs.msg import ControllerStatus

    node, ex, ctl, truth, status, instruments = run_sim_stack(procs, ros_context, 6.0)
    wait_until(node, ex, lambda: len(truth) >= 590, 10, "all truth messages")
    assert ctl.alive(), ctl.log()[-2000:]
    tracking = [s for s in status if s.mode == ControllerStatus.MODE_TRACKING]
    assert len(tracking) > 0.8 * len(status), {s.reason for s in status}
    assert max(t.rcm_error_mm for t in truth) < 1.0
    assert np.mean([t.tip_in_view for t in truth]) > 0.95
    assert max(s.qp_max_violation for s in status) <= 1e-6
    # the one instrument of this scene, identified on the instruments topic
    ids = [[i.id for i in m.instruments if i.visible] for m in instruments]
    assert sum(len(x) == 1 for x in ids) > 0.8 * len(ids), ids[-20:]
    assert len({x[0] for x in ids if x}) == 1, "the instrument kept one identity"
    # the stamps are simulated time: 100 Hz steps from 0
    stamps = np.array([t.header.stamp.sec + 1e-9 * t.header.stamp.nanosec for t in truth])
    # (a busy test process may miss a few of the 600 messages, as the wait above allows: every
    # step between two received ones is a whole number of 10 ms steps, never repeated)
    steps = np.diff(stamps) / 0.01
    assert stamps[0] == pytest.approx(0.0, abs=1e-9)
    assert (steps > 0.5).all() and np.allclose(steps, np.round(steps), atol=1e-4), steps[steps != 1.0]


@pytest.mark.timeout(240)
def test_sim_stack_keeps_two_instruments_in_view_with_the_fit(procs, ros_context):
    """Scenario 'spread' (the tools move 20 -> 110 mm apart over 8 s): the tracker reports both
    with their identities and the fit withdraws so that both stay in view."""
    from lapcam_msgs.msg import ControllerStatus

    node, ex, ctl, truth, status, instruments = run_sim_stack(
        procs, ros_context, 10.0, ["-p", "framing.mode:=fit"], ["-p", "scenario:=spread"])
    wait_until(node, ex, lambda: len(truth) >= 990, 10, "all truth messages")
    assert ctl.alive(), ctl.log()[-2000:]
    both = [t.tip_in_view and t.second_tip_in_view for t in truth if t.second_present]
    assert len(both) > 900 and np.mean(both) > 0.95, np.mean(both)
    lam = [s.lambda_ratio for s in status if s.mode == ControllerStatus.MODE_TRACKING]
    assert max(lam) - lam[0] > 0.1, "the fit withdrew the scope as the tools spread"
    pairs = [{i.id for i in m.instruments if i.visible} for m in instruments]
    assert sum(p == {"left", "right"} for p in pairs) > 0.5 * len(pairs), pairs[-10:]


@pytest.mark.timeout(120)
def test_camera_stream_video_and_rejection(procs, ros_context, realdata):
    from rclpy.node import Node
    from sensor_msgs.msg import CameraInfo, Image

    from lapcam_nodes.common import SENSOR_QOS

    ctx, ex = ros_context
    node = Node("viewer", context=ctx)
    ex.add_node(node)
    images, infos = [], []
    node.create_subscription(Image, "/camera/image_raw", images.append, SENSOR_QOS)
    node.create_subscription(CameraInfo, "/camera/camera_info", infos.append, SENSOR_QOS)
    video = str(realdata / "cholec_smoke_1000f_256px.mp4")
    good = procs("lapcam_nodes.camera_stream",
                 ["--params-file", "config/camera.yaml", "-p", "source:=video", "-p", f"video_path:={video}",
                  "-p", "width:=256", "-p", "height:=256"], "camera_video")
    wait_until(node, ex, lambda: len(images) >= 30 and len(infos) >= 30, 60,
               f"30 frames (log: {good.log()[-1500:]})")
    im, info = images[-1], infos[-1]
    assert (im.width, im.height, im.encoding) == (256, 256, "rgb8") and len(im.data) == 256 * 256 * 3
    assert (info.width, info.height) == (256, 256) and info.k[2] == 128.0 and info.k[0] == info.k[4]
    good.stop()
    # A config that does not match the file: every frame rejected with a clear reason, nothing published.
    t_bad = time.time()  # frames stamped after this could only come from the mismatched stream
    bad = procs("lapcam_nodes.camera_stream",
                ["--params-file", "config/camera.yaml", "-p", "source:=video", "-p", f"video_path:={video}"],
                "camera_mismatch")
    wait_until(node, ex, lambda: "frame rejected: 256x256, camera config says 640x480" in bad.log(), 60,
               "a logged rejection")
    assert bad.alive()
    assert not [m for m in images if m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec > t_bad]
