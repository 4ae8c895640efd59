"""Small helpers every lapcam node shares: QoS, parameter files, start-up."""
from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Callable

import rclpy
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

REPO_ROOT = Path(__file__).resolve().parent.parent

#: Camera images and derived per-frame signals: latest wins, never block the source.
SENSOR_QOS = qos_profile_sensor_data
#: Commands and states: every message matters.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE)
#: Latched: late joiners get the last value (e-stop, cleaning state).
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def resolve_path(path: str) -> Path:
    """Config paths are relative to the repository root unless absolute."""
    p = Path(os.path.expanduser(path))
    return p if p.is_absolute() else REPO_ROOT / p


def stamp_to_sec(stamp) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def now_sec(node: Node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def declare(node: Node, **defaults) -> dict:
    """Declare parameters with defaults and return their current values."""
    out = {}
    for name, value in defaults.items():
        node.declare_parameter(name, value)
        out[name] = node.get_parameter(name).value
    return out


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
