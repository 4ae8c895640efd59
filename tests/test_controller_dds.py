"""The controller as a separate process over real DDS: stale-input hold, e-stop latch
and reset, rejection of non-finite input. The test plays the arm driver, camera and
tracker; it waits for the state it checks (status messages), never for fixed sleeps."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from dds_utils import REPO, NodeProcess, wait_until

pytestmark = [pytest.mark.dds, pytest.mark.timeout(180)]

ROBOT = yaml.safe_load((REPO / "config/robot.yaml").read_text())["/**"]["ros__parameters"]
Q0 = np.array(ROBOT["initial_joint_positions"])


@pytest.fixture
def controller(tmp_path):
    import os

    proc = NodeProcess.module(
        "lapcam_nodes.ibvs_rcm_controller",
        ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
         "--params-file", "config/controller.yaml", "-p", "mode:=baseline",
         # a loaded 2-core machine can delay the test's own 100 Hz publisher by tens of ms
         "-p", "joint_state_timeout:=0.5"],
        dict(os.environ), tmp_path, "controller")
    yield proc
    rc = proc.stop()
    assert rc in (0, -2, 130), f"controller exited with {rc}:\n{proc.log()[-3000:]}"


class FakeRig:
    """Arm driver + camera + tracker, as seen by the controller."""

    def __init__(self, ctx, executor):
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo, JointState
        from std_msgs.msg import Bool, Float64MultiArray
        from std_srvs.srv import Trigger

        from lapcam_msgs.msg import ControllerStatus, ToolObservation
        from lapcam_nodes import topics
        from lapcam_nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

        self.node = Node("fake_rig", context=ctx)
        executor.add_node(self.node)
        self.ex = executor
        self.JointState, self.CameraInfo, self.ToolObservation = JointState, CameraInfo, ToolObservation
        self.js_pub = self.node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        self.info_pub = self.node.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
        self.tool_pub = self.node.create_publisher(ToolObservation, topics.TOOL_TIP, SENSOR_QOS)
        self.estop_pub = self.node.create_publisher(Bool, topics.ESTOP, LATCHED_QOS)
        self.Bool = Bool
        self.reset_client = self.node.create_client(Trigger, topics.ESTOP_RESET)
        self.Trigger = Trigger
        self.status: list = []
        self.commands: list = []
        self.node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS,
                                      lambda m: self.status.append(m), RELIABLE_QOS)
        self.node.create_subscription(Float64MultiArray, topics.VELOCITY_COMMAND,
                                      lambda m: self.commands.append(np.array(m.data)), RELIABLE_QOS)
        self.send_joints = True
        self.send_tool = True
        self.q = Q0.copy()
        self.tool_uv = (420.0, 300.0)
        self.tool_nan = False
        self.node.create_timer(0.01, self._tick)

    def _tick(self):
        stamp = self.node.get_clock().now().to_msg()
        if self.send_joints:
            js = self.JointState()
            js.header.stamp = stamp
            js.name = [f"joint{i}" for i in range(1, 8)]
            js.position = self.q.tolist()
            self.js_pub.publish(js)
        info = self.CameraInfo(width=640, height=480)
        info.header.stamp = stamp
        self.info_pub.publish(info)
        if self.send_tool:
            t = self.ToolObservation(visible=True, u=self.tool_uv[0], v=self.tool_uv[1], confidence=0.9,
                                     depth=math.nan)
            if self.tool_nan:
                t.u = math.nan
            t.header.stamp = stamp
            self.tool_pub.publish(t)

    def wait_status(self, pred, timeout, what):
        start = len(self.status)
        wait_until(self.node, self.ex, lambda: any(pred(s) for s in self.status[start:]), timeout, what)
        return next(s for s in self.status[start:] if pred(s))

    def wait_connected(self, controller):
        wait_until(self.node, self.ex, lambda: self.status and self.js_pub.get_subscription_count() > 0,
                   60, f"controller status (log: {controller.log()[-2000:]})")

    def next_commands_zero(self, n=10, skip=3):
        """The commands that follow now (a few may still be in flight) are all zero."""
        start = len(self.commands)
        wait_until(self.node, self.ex, lambda: len(self.commands) >= start + skip + n, 10, f"{n} commands")
        return all(np.all(c == 0.0) for c in self.commands[start + skip:])


@pytest.fixture
def rig(ros_context):
    ctx, ex = ros_context
    r = FakeRig(ctx, ex)
    yield r
    r.node.destroy_node()


def tracking(s):
    return s.mode == 1 and s.active_source == "baseline"


def test_tracks_then_holds_on_stale_inputs(controller, rig):
    from lapcam_msgs.msg import ControllerStatus

    rig.wait_connected(controller)
    s = rig.wait_status(tracking, 30, "tracking")
    assert s.qp_ok and s.rcm_error_mm < 0.1
    wait_until(rig.node, rig.ex, lambda: rig.commands and np.abs(rig.commands[-1]).max() > 1e-4, 10,
               "a non-zero joint velocity command")

    rig.send_tool = False
    s = rig.wait_status(lambda s: s.reason == "tool stale", 10, "hold on stale tool")
    assert s.mode == ControllerStatus.MODE_HOLD
    assert rig.next_commands_zero()

    rig.send_tool = True
    rig.wait_status(tracking, 10, "tracking again")
    rig.send_joints = False
    s = rig.wait_status(lambda s: s.reason == "joint_states stale", 10, "hold on stale joint_states")
    assert s.mode == ControllerStatus.MODE_HOLD
    assert rig.next_commands_zero()


def test_estop_latches_until_reset(controller, rig):
    from lapcam_msgs.msg import ControllerStatus

    rig.wait_connected(controller)
    rig.wait_status(tracking, 30, "tracking")
    rig.estop_pub.publish(rig.Bool(data=True))
    rig.wait_status(lambda s: s.mode == ControllerStatus.MODE_ESTOP, 10, "e-stop")
    assert rig.reset_client.wait_for_service(timeout_sec=10)

    def reset():
        fut = rig.reset_client.call_async(rig.Trigger.Request())
        wait_until(rig.node, rig.ex, fut.done, 10, "reset service reply")
        return fut.result()

    r = reset()                                   # the button still reads pressed: refused
    assert not r.success and "still reads pressed" in r.message
    rig.wait_status(lambda s: s.mode == ControllerStatus.MODE_ESTOP and "reset refused" in s.reason, 10,
                    "the refusal in the status")
    rig.estop_pub.publish(rig.Bool(data=False))  # releasing the button does not release the latch
    n0 = len(rig.status)
    wait_until(rig.node, rig.ex, lambda: len(rig.status) > n0 + 50, 10, "50 more cycles")
    assert all(s.mode == ControllerStatus.MODE_ESTOP for s in rig.status[n0 + 5:])
    assert rig.next_commands_zero(20)

    r = reset()
    assert r.success and "e-stop" in r.message
    rig.wait_status(tracking, 10, "tracking after reset")


def test_non_finite_input_rejected_and_holds(controller, rig):
    from lapcam_msgs.msg import ControllerStatus

    rig.wait_connected(controller)
    rig.wait_status(tracking, 30, "tracking")
    rig.tool_nan = True
    s = rig.wait_status(lambda s: s.reason == "tool stale", 10, "hold on NaN tool input")
    assert s.mode == ControllerStatus.MODE_HOLD
    rig.q = Q0.copy()
    rig.q[3] = math.nan
    s = rig.wait_status(lambda s: s.reason == "joint_states stale", 10, "hold on NaN joint_states")
    assert rig.next_commands_zero()
    assert all(np.all(np.isfinite(c)) for c in rig.commands)
    wait_until(rig.node, rig.ex, lambda: "rejected" in controller.log(), 10, "a logged rejection")
    log = controller.log()
    assert "tool observation rejected: non-finite" in log and "joint_states rejected" in log


def test_position_interface_publishes_positions_on_the_position_topic(tmp_path, rig):
    """command_interface: position integrates in the core and publishes on the position topic
    (ros2_control's JointGroupPositionController), nothing on the velocity topic; the log names
    the camera model in force and why a CameraInfo without focal lengths was not taken."""
    import os

    from std_msgs.msg import Float64MultiArray

    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS

    proc = NodeProcess.module(
        "lapcam_nodes.ibvs_rcm_controller",
        ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
         "--params-file", "config/controller.yaml", "-p", "mode:=baseline", "-p", "command_interface:=position",
         "-p", "joint_state_timeout:=0.5"], dict(os.environ), tmp_path, "controller_position")
    positions: list = []
    rig.node.create_subscription(Float64MultiArray, topics.POSITION_COMMAND,
                                 lambda m: positions.append(np.array(m.data)), RELIABLE_QOS)
    try:
        rig.wait_connected(proc)
        rig.wait_status(tracking, 30, "tracking")
        wait_until(rig.node, rig.ex, lambda: len(positions) > 20, 10, "position commands")
        assert all(p.shape == (7,) and np.all(np.isfinite(p)) for p in positions)
        assert np.abs(positions[0] - Q0).max() < 0.01         # integrated from the measured pose
        assert not rig.commands                                 # nothing on the velocity topic
        log = proc.log()
        assert "camera: configured camera model" in log
        assert "camera_info rejected: CameraInfo.k has no focal lengths" in log
        assert topics.POSITION_COMMAND in log
    finally:
        rc = proc.stop()
    assert rc in (0, -2, 130), proc.log()[-3000:]


def test_midpoint_framing_follows_both_instruments_from_the_tracker_topic(tmp_path, rig):
    """framing.mode: midpoint takes both tools from /lapcam/instruments: the status reports their
    midpoint as the feature; when the instruments stop, it follows the primary tool again."""
    import os

    from lapcam_msgs.msg import Instrument, InstrumentArray
    from lapcam_nodes import topics
    from lapcam_nodes.common import SENSOR_QOS

    proc = NodeProcess.module(
        "lapcam_nodes.ibvs_rcm_controller",
        ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
         "--params-file", "config/controller.yaml", "-p", "mode:=baseline", "-p", "framing.mode:=midpoint",
         "-p", "joint_state_timeout:=0.5"], dict(os.environ), tmp_path, "controller_midpoint")
    pub = rig.node.create_publisher(InstrumentArray, topics.INSTRUMENTS, SENSOR_QOS)
    send = {"on": True}

    def tick():
        if send["on"]:
            msg = InstrumentArray(instruments=[Instrument(id="left", visible=True, u=200.0, v=260.0, confidence=0.9),
                                               Instrument(id="right", visible=True, u=420.0, v=300.0, confidence=0.9)])
            msg.header.stamp = rig.node.get_clock().now().to_msg()
            pub.publish(msg)

    rig.node.create_timer(0.02, tick)
    try:
        rig.wait_connected(proc)
        rig.wait_status(lambda s: tracking(s) and abs(s.feature[0] - 310.0) < 1e-6 and abs(s.feature[1] - 280.0) < 1e-6,
                        30, "the midpoint of both instruments as the feature")
        send["on"] = False
        rig.wait_status(lambda s: tracking(s) and abs(s.feature[0] - 420.0) < 1e-6, 10,
                        "the primary tool again once the instruments are stale")
    finally:
        rc = proc.stop()
    assert rc in (0, -2, 130), proc.log()[-3000:]
