"""Small helpers every lapcam node shares: QoS, parameter files, health, start-up."""
from __future__ import annotations

import os
import signal
import sys
import time
from collections import deque
from typing import Callable, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from lapcam_nodes.core.params import REPO_ROOT, resolve_path  # noqa: F401 (re-exported)
from lapcam_nodes.core.params import coerce, flat_defaults, from_flat
from lapcam_nodes.description import RobotConfig

T = TypeVar("T")

#: Camera images and derived per-frame signals: latest wins, never block the source.
SENSOR_QOS = qos_profile_sensor_data
#: Commands and states: every message matters.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE)
#: Every message, and a reader that falls behind for a while loses none (records, evaluation).
TRUTH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                       reliability=ReliabilityPolicy.RELIABLE)
#: Latched: late joiners get the last value (e-stop, cleaning state).
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: config/robot.yaml keys, shared by the simulator and the controller (RobotConfig's defaults).
ROBOT_PARAMS = flat_defaults(RobotConfig)


def stamp_to_sec(stamp) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def now_sec(node: Node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def declare(node: Node, **defaults) -> dict:
    """Declare node-level parameters (topics, rates) with defaults and return their values."""
    out = {}
    for name, default in defaults.items():
        node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
        out[name] = coerce(name, node.get_parameter(name).value, default)
    return out


def declare_params(node: Node, cls: type[T], prefix: str = "") -> T:
    """Declare every field of a core's settings dataclass as a ROS parameter (its default the
    dataclass's) and build the settings from what the node was given (-p, params files)."""
    values = declare(node, **flat_defaults(cls, prefix))
    return from_flat(cls, values, prefix)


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


DIAGNOSTICS_TOPIC = "/diagnostics"
OK, WARN, ERROR, STALE = (bytes([i]) for i in range(4))   # DiagnosticStatus levels


class RateMeter:
    """Events per second and their latencies over a sliding window (for diagnostics)."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s
        self._t: deque[float] = deque()
        self._lat: deque[float] = deque()
        self.count = 0

    def tick(self, latency_ms: float = float("nan")) -> None:
        now = time.monotonic()
        self._t.append(now)
        self._lat.append(latency_ms)
        self.count += 1
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()
            self._lat.popleft()

    def rate(self) -> float:
        now = time.monotonic()
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()
            self._lat.popleft()
        if len(self._t) < 2:
            return 0.0
        span = min(self.window_s, now - self._t[0])    # a meter younger than its window
        return (len(self._t) - 1) / span if span > 0 else 0.0

    def latency_ms(self, pct: float) -> float:
        lat = sorted(x for x in self._lat if x == x)
        return lat[min(len(lat) - 1, int(pct / 100.0 * len(lat)))] if lat else float("nan")


class Health:
    """Publishes one DiagnosticStatus for this node on /diagnostics at 1 Hz, the standard way
    ROS users watch a robot. The timer runs on the steady clock, so a node on simulated time
    still reports while /clock stands still. ``report()`` returns (level, message, {key: value})."""

    def __init__(self, node: Node, report: Callable[[], tuple[bytes, str, dict]], period_s: float = 1.0):
        self.node, self.report = node, report
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        try:
            level, message, values = self.report()
        except Exception as e:  # a broken report must not take the node down
            level, message, values = ERROR, f"health report failed: {e}", {}
        st = DiagnosticStatus(level=level, name=self.node.get_fully_qualified_name(), message=message,
                              hardware_id="lapcam",
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)


def diagnostic_values(msg: DiagnosticArray, name: str) -> dict[str, str] | None:
    """The key/values a node named ``name`` (fully qualified) reported in ``msg``, or None."""
    for st in msg.status:
        if st.name == name:
            return {kv.key: kv.value for kv in st.values}
    return None


def run(node_factory: Callable[[], Node], args=None) -> int:
    """Spin a node until SIGINT/SIGTERM, then shut down cleanly: ``node.close()`` runs while
    the context is still alive, so a node can still publish on the way out (the controller
    brakes to rest and sends zero) and files get closed.

    rclpy's own signal handlers are off (they shut the context down before close() could
    publish); SIGINT/SIGTERM set a flag (raising from a handler can land inside rclpy's C++
    calls and surface as an unrelated error), and the spin loop wakes at least every 0.1 s
    to see it, even in a node with nothing to do."""
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = node_factory()
    stop = {"signal": None}

    def _stop(signum, _frame):
        stop["signal"] = signum

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and stop["signal"] is None:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # a second Ctrl-C must not cut close() short
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        close = getattr(node, "close", None)
        if close is not None:
            close()
        executor.remove_node(node)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
