"""Small helpers every lapcam node shares: QoS, parameter files, start-up."""
from __future__ import annotations

import os
import signal
import sys
from typing import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from lapcam_nodes.core.params import REPO_ROOT, resolve_path  # noqa: F401 (re-exported)

#: Camera images and derived per-frame signals: latest wins, never block the source.
SENSOR_QOS = qos_profile_sensor_data
#: Commands and states: every message matters.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE)
#: Latched: late joiners get the last value (e-stop, cleaning state).
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: config/robot.yaml keys, shared by the simulator, the controller and the supervisor.
ROBOT_PARAMS = dict(
    urdf_path="sim/urdf/er7pro_scope.urdf", joint_names=[f"joint{i}" for i in range(1, 8)],
    scope_base_frame="scope_base", scope_tip_frame="scope_tip", camera_frame="camera_optical",
    scope_length=0.38, trocar_xyz=[0.65, 0.0, 0.15], lambda_initial=0.55,
    initial_joint_positions=[0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0])
#: config/camera.yaml keys (the renderer, camera_stream's CameraInfo and the controller's K).
CAMERA_PARAMS = dict(width=640, height=480, vertical_fov_deg=60.0, near_clip=0.002, far_clip=0.6,
                     frame_id="camera_optical")


def stamp_to_sec(stamp) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def now_sec(node: Node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def _coerce(name: str, value, default):
    """Give a parameter its default's type, so `duration:=5` works for a float and a
    YAML list like [0, 0, -1, 0.07] for a float array; refuse anything else."""
    try:
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise TypeError
            return value
        if isinstance(default, float):
            return float(value)
        if isinstance(default, int):
            if isinstance(value, float) and not value.is_integer():
                raise TypeError
            return int(value)
        if isinstance(default, (list, tuple)) and default and isinstance(default[0], float):
            return [float(x) for x in value]
        return value
    except (TypeError, ValueError):
        raise ValueError(f"parameter '{name}': {value!r} is not a {type(default).__name__}") from None


def declare(node: Node, **defaults) -> dict:
    """Declare parameters with defaults and return their current values."""
    out = {}
    for name, default in defaults.items():
        node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
        out[name] = _coerce(name, node.get_parameter(name).value, default)
    return out


def set_realtime_priority(priority: int) -> str:
    """SCHED_FIFO for a control loop, as real-time robot stacks run theirs. Needs root or
    CAP_SYS_NICE (or an rtprio limit); without it the loop runs at normal priority."""
    if priority <= 0:
        return "normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return f"SCHED_FIFO priority {priority}"
    except (PermissionError, OSError) as e:
        return f"SCHED_FIFO {priority} not permitted ({e}); normal scheduling"


def run(node_factory: Callable[[], Node], args=None) -> int:
    """Spin a node until SIGINT/SIGTERM; shut down cleanly so files get closed."""
    rclpy.init(args=args if args is not None else sys.argv)
    node = node_factory()

    def _stop(*_):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        close = getattr(node, "close", None)
        if close is not None:
            close()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
