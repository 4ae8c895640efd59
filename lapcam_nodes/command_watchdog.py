"""command_watchdog: the arm side's command timeout, for drivers that offer none.

ros2_control's forward-command controllers (JointGroupVelocityController,
JointGroupPositionController) keep their last command for ever: if the process that
streams commands dies (kill -9, a crash, a lost network), the arm keeps moving. This
small relay sits between the controller and the driver: the controller publishes on
``input_topic``, this node forwards every command to ``output_topic`` and, when none has
arrived for ``timeout_s`` (steady clock, so a stopped /clock cannot hide it), brakes:
in velocity mode it scales the last velocity down to zero (at most ``decel`` rad/s^2 on
any joint, the direction kept so the pivot holds to first order) and then streams zeros; in position mode it holds the last commanded position (a position
controller then stops there). It keeps doing so at ``rate_hz`` until commands resume.

It is deliberately tiny (no model, no solver): the less it does, the less can go wrong.
Run it on the arm's computer, beside the driver:

    python -m lapcam_nodes.command_watchdog --ros-args -p input_topic:=/lapcam/joint_commands \
        -p output_topic:=/velocity_controller/commands -p timeout_s:=0.05
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from lapcam_nodes import topics
from lapcam_nodes.common import ERROR, OK, RELIABLE_QOS, Health, declare, run
from lapcam_nodes.core.braking import brake_step


class CommandWatchdog(Node):
    def __init__(self):
        super().__init__("command_watchdog")
        p = declare(self, input_topic=topics.JOINT_COMMANDS_UNGUARDED, output_topic=topics.VELOCITY_COMMAND,
                    command_interface="velocity", timeout_s=0.05, decel=2.0, rate_hz=100.0)
        if p["command_interface"] not in ("velocity", "position"):
            raise ValueError("command_interface must be 'velocity' or 'position'")
        self.p = p
        self.last: np.ndarray | None = None
        self.last_t = -float("inf")
        self.tripped = False
        self.trips = 0
        self.forwarded = 0
        self.pub = self.create_publisher(Float64MultiArray, p["output_topic"], RELIABLE_QOS)
        self.create_subscription(Float64MultiArray, p["input_topic"], self.on_command, RELIABLE_QOS)
        self.create_timer(1.0 / p["rate_hz"], self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        Health(self, self.report)
        self.get_logger().info(f"{p['input_topic']} -> {p['output_topic']} ({p['command_interface']}), "
                               f"timeout {1e3 * p['timeout_s']:.0f} ms")

    def on_command(self, msg: Float64MultiArray):
        x = np.asarray(msg.data, dtype=float)
        if not np.all(np.isfinite(x)) or (self.last is not None and x.shape != self.last.shape):
            self.get_logger().warning("command rejected (non-finite or wrong size): braking instead",
                                      throttle_duration_sec=1.0)
            return
        self.last, self.last_t = x, time.monotonic()
        if self.tripped:
            self.tripped = False
            self.get_logger().info("commands resumed")
        self.forwarded += 1
        self.pub.publish(msg)

    def on_timer(self):
        if self.last is None or time.monotonic() - self.last_t <= self.p["timeout_s"]:
            return
        if not self.tripped:
            self.tripped = True
            self.trips += 1
            self.get_logger().error(f"no command for {time.monotonic() - self.last_t:.3f} s: braking to rest")
        if self.p["command_interface"] == "velocity":   # scaled as a whole: the motion keeps the pivot
            self.last = brake_step(self.last, self.p["decel"] / self.p["rate_hz"])
        self.pub.publish(Float64MultiArray(data=self.last.tolist()))

    def report(self):
        if self.tripped:
            return ERROR, "no commands: braking / holding", dict(trips=self.trips, forwarded=self.forwarded)
        return OK, "forwarding", dict(trips=self.trips, forwarded=self.forwarded)


def main(args=None):
    return run(CommandWatchdog, args)


if __name__ == "__main__":
    main()
