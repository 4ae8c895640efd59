"""sim_node: the pybullet ER7 Pro + scope standing in for the arm driver and camera.

It offers the real arm's interface (joint_states; joint velocities on a
ros2_control forward-command topic), so swapping it for the arm is a change of
parameters. It renders the scope-tip camera, and publishes the ground truth needed
for metrics on a separate topic that no control code reads.

Time: by default it owns /clock (simulated time) and steps in lockstep with the
controller: after publishing the state of step k it waits (up to
``lockstep_timeout`` of wall time) for the next joint command, then steps. The loop
is then reproducible and the renderer's speed only sets the real-time factor.
``use_wall_time:=true`` paces it by the wall clock instead and does not wait.
Command watchdog, as a real arm's driver must have one: once the last command is older
than ``command_timeout`` (sim time), the arm brakes to rest at ``watchdog_decel``
(rad/s^2, the controller's acceleration limit) and stays there until commands resume:
a controller killed with -9 publishes nothing, and its last command must not stay in force.
The braking scales the whole joint velocity down (``brake_step``), so the motion keeps its
direction and with it the pivot, to first order; braking each joint on its own would not.
"""
from __future__ import annotations

import math
import signal
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray

from lapcam_msgs.msg import SimTruth
from lapcam_nodes import topics
from lapcam_nodes.common import (OK, RELIABLE_QOS, TRUTH_QOS, ROBOT_PARAMS, SENSOR_QOS, WARN, Health, declare, declare_params,
                                 resolve_path)
from lapcam_nodes.core.braking import brake_step
from lapcam_nodes.image_codec import camera_info, rgb_to_image
from lapcam_nodes.core.camera import CameraModel
from sim.world import SimWorld, WorldConfig


def _time_msg(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        p = declare(
            self,
            **ROBOT_PARAMS,
            scenario="sweep", seed=0, view_angle_deg=0.0, duration=0.0,
            physics_rate=100.0, camera_rate=30.0, use_wall_time=False, lockstep=True,
            lockstep_timeout=0.5, command_timeout=0.02, watchdog_decel=2.0, publish_truth=True,
            command_topic=topics.VELOCITY_COMMAND, joint_states_topic=topics.JOINT_STATES,
            image_topic=topics.SIM_IMAGE, camera_info_topic=topics.SIM_CAMERA_INFO,
            truth_topic=topics.SIM_TRUTH, wait_for_nodes=[""], wait_for_subscribers=[""], wait_for_subscribers_skip=[""],
            startup_timeout=30.0, progress_period=10.0,
        )
        self.p = p
        self.cam = declare_params(self, CameraModel)     # rendered with exactly this K (any cx, cy)
        cfg = WorldConfig(
            urdf_path=str(resolve_path(p["urdf_path"])), joint_names=list(p["joint_names"]),
            initial_q=list(p["initial_joint_positions"]), trocar_xyz=list(p["trocar_xyz"]),
            lambda_initial=p["lambda_initial"], scope_length=p["scope_length"], camera=self.cam,
            scenario=p["scenario"], seed=int(p["seed"]), view_angle_deg=p["view_angle_deg"])
        self.world = SimWorld(cfg)
        self.dt = 1.0 / p["physics_rate"]
        self.frame_dt = 1.0 / p["camera_rate"]
        self.next_frame_t = 0.0
        self.qdot_cmd = np.zeros(len(cfg.joint_names))
        self.cmd_t = -math.inf
        self.cmd_count = 0
        self.watchdog_trips = 0
        self.watchdog_on = False
        self.frames = 0
        self.in_view = [0, 0]              # truth samples with the tip in view, all (progress only)
        self.sim_time = not p["use_wall_time"]
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if self.sim_time else None
        self.js_pub = self.create_publisher(JointState, p["joint_states_topic"], SENSOR_QOS)
        self.image_pub = self.create_publisher(Image, p["image_topic"], SENSOR_QOS)
        self.info_pub = self.create_publisher(CameraInfo, p["camera_info_topic"], SENSOR_QOS)
        # evaluation reads every step: a deep history, so a slow metrics reader loses none when
        # the lockstep sim runs many times faster than real time
        self.truth_pub = self.create_publisher(SimTruth, p["truth_topic"], TRUTH_QOS)
        self.create_subscription(Float64MultiArray, p["command_topic"], self.on_command, RELIABLE_QOS)
        Health(self, lambda: ((WARN if self.watchdog_on else OK),
                              "command watchdog braking" if self.watchdog_on else f"t = {self.world.t:.2f} s",
                              dict(sim_time=f"{self.world.t:.3f}", frames=self.frames, commands=self.cmd_count,
                                   watchdog_trips=self.watchdog_trips)))
        self.get_logger().info(f"scenario {p['scenario']} seed {p['seed']}, "
                               f"{'sim time, lockstep' if self.sim_time and p['lockstep'] else 'wall time'}, "
                               f"camera {self.cam.width}x{self.cam.height} at {p['camera_rate']:.0f} Hz")

    def on_command(self, msg: Float64MultiArray):
        q = np.asarray(msg.data, dtype=float)
        if q.shape != self.qdot_cmd.shape:
            self.get_logger().warning(f"command rejected: {q.size} values for {self.qdot_cmd.size} joints",
                                      throttle_duration_sec=1.0)
            return
        if not np.all(np.isfinite(q)):
            self.get_logger().warning("command rejected: non-finite joint velocity", throttle_duration_sec=1.0)
            q = np.zeros_like(q)
        self.qdot_cmd = q
        self.cmd_t = self.world.t
        self.cmd_count += 1

    def stamp(self) -> Time:
        return _time_msg(self.world.t) if self.sim_time else self.get_clock().now().to_msg()

    def publish_state(self):
        stamp = self.stamp()
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=stamp))
        js = JointState()
        js.header.stamp = stamp
        js.name = list(self.world.joint_names)
        js.position = [float(x) for x in self.world.q]
        js.velocity = [float(x) for x in self.world.qdot]
        self.js_pub.publish(js)
        if self.world.t + 1e-9 >= self.next_frame_t:
            self.next_frame_t += self.frame_dt
            rgb = self.world.render()
            self.image_pub.publish(rgb_to_image(rgb, stamp, self.cam.frame_id))
            self.info_pub.publish(camera_info(self.cam.K, self.cam.width, self.cam.height, stamp,
                                              self.cam.frame_id))
            self.frames += 1
        if self.p["publish_truth"]:
            msg = self.truth_msg(stamp)
            self.in_view[0] += int(msg.tip_in_view)
            self.in_view[1] += 1
            self.truth_pub.publish(msg)

    def truth_msg(self, stamp) -> SimTruth:
        tr = self.world.truth()
        m = SimTruth()
        m.header.stamp = stamp
        m.header.frame_id = "world"
        m.tool_tip.x, m.tool_tip.y, m.tool_tip.z = (float(x) for x in tr.tool_tip_world)
        m.tip_in_view = bool(tr.tip_in_view)
        m.tip_u, m.tip_v = float(tr.tip_uv[0]), float(tr.tip_uv[1])
        m.tip_depth = float(tr.tip_depth)
        m.rcm_point.x, m.rcm_point.y, m.rcm_point.z = (float(x) for x in tr.rcm_point)
        m.trocar.x, m.trocar.y, m.trocar.z = (float(x) for x in tr.trocar)
        m.rcm_error_mm = float(tr.rcm_error_mm)
        m.lambda_ratio = float(tr.lambda_ratio)
        if tr.second_tip_uv is not None:
            m.second_present, m.second_tip_in_view = bool(tr.second_present), bool(tr.second_tip_in_view)
            m.second_tip_u, m.second_tip_v = float(tr.second_tip_uv[0]), float(tr.second_tip_uv[1])
        else:
            m.second_tip_u = m.second_tip_v = math.nan
        pos, quat = tr.camera_pose
        m.camera_pose.position.x, m.camera_pose.position.y, m.camera_pose.position.z = (float(x) for x in pos)
        o = m.camera_pose.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in quat)
        return m

    def advance(self):
        age = self.world.t - self.cmd_t
        if age > self.p["command_timeout"] + 1e-9:
            if not self.watchdog_on:
                self.watchdog_on = True
                self.watchdog_trips += 1
                self.get_logger().warning(f"command watchdog: no command for {age:.3f} s: braking to rest")
            self.world.step(self.dt, brake_step(self.world.qdot, self.p["watchdog_decel"] * self.dt))
        else:
            if self.watchdog_on:
                self.watchdog_on = False
                self.get_logger().info("command watchdog: commands resumed")
            self.world.step(self.dt, self.qdot_cmd)

    def _missing(self) -> set[str]:
        nodes = {n.lstrip("/") for n in self.p["wait_for_nodes"] if n}
        missing = nodes - set(self.get_node_names())
        mine = [self.p["joint_states_topic"], self.p["image_topic"], self.p["camera_info_topic"]]
        if self.clock_pub is not None:
            mine.append("/clock")
        if self.p["publish_truth"]:
            mine.append(self.p["truth_topic"])
        skip = set(self.p["wait_for_subscribers_skip"])       # topics those subscribers leave out
        for sub in (n.lstrip("/") for n in self.p["wait_for_subscribers"] if n):
            for topic in (t for t in mine if t not in skip):
                if sub not in {i.node_name for i in self.get_subscriptions_info_by_topic(topic)}:
                    missing.add(f"{sub} on {topic}")
        return missing

    def wait_for_nodes(self):
        """Start the clock only once the nodes that must see step 0 are there (a recorder
        must be subscribed to every topic of ours, or it misses the first messages)."""
        deadline = time.monotonic() + self.p["startup_timeout"]
        while rclpy.ok():
            missing = self._missing()
            if not missing:
                time.sleep(0.3)  # endpoint matching follows discovery closely
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(f"starting without {sorted(missing)}")
                return
            rclpy.spin_once(self, timeout_sec=0.1)

    def run(self):
        """Main loop (not rclpy.spin: this node owns time)."""
        self.wait_for_nodes()
        duration = float(self.p["duration"])
        lockstep = self.sim_time and self.p["lockstep"]
        wall0 = time.monotonic()
        period = float(self.p["progress_period"])
        next_report = wall0 + period
        while rclpy.ok() and (duration <= 0 or self.world.t < duration - 1e-9):
            if period > 0 and time.monotonic() >= next_report:
                next_report += period
                self.get_logger().info(self.progress(duration, time.monotonic() - wall0))
            seen = self.cmd_count
            self.publish_state()
            if lockstep:
                deadline = time.monotonic() + self.p["lockstep_timeout"]
                while self.cmd_count == seen and time.monotonic() < deadline and rclpy.ok():
                    rclpy.spin_once(self, timeout_sec=0.002)
            else:
                target = wall0 + self.world.t + self.dt
                while rclpy.ok():
                    rclpy.spin_once(self, timeout_sec=max(0.0, min(0.002, target - time.monotonic())))
                    if time.monotonic() >= target:
                        break
            self.advance()
        wall = time.monotonic() - wall0
        self.get_logger().info(f"done: {self.world.t:.2f} s simulated in {wall:.1f} s wall "
                               f"(real-time factor {self.world.t / max(wall, 1e-9):.2f}), {self.frames} frames, "
                               f"{self.world.rejected_commands} non-finite commands")

    def progress(self, duration: float, wall: float) -> str:
        """One line for a person watching a long run: how far, how fast, how well, how long to go."""
        rtf = self.world.t / max(wall, 1e-9)
        line = f"sim {self.world.t:.1f}" + (f" / {duration:.0f} s" if duration > 0 else " s")
        line += f", real-time factor {rtf:.2f}"
        if self.in_view[1]:
            line += f", tip in view {100.0 * self.in_view[0] / self.in_view[1]:.0f} % so far"
        if duration > 0 and rtf > 0:
            left = (duration - self.world.t) / rtf
            line += f", ETA {int(left // 60)} min {int(left % 60):02d} s"
        return line

    def close(self):
        self.world.close()


def main(args=None):
    rclpy.init(args=args if args is not None else sys.argv)
    node = SimNode()
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    try:
        node.run()
    except KeyboardInterrupt:
        pass
    finally:
        node.close()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    main()
