"""ibvs_rcm_controller: 100 Hz IBVS-RCM control behind the QP safety filter.

Thin shell around lapcam_nodes.core.controller.ControllerCore: it turns messages
into `set_*` calls (stamped with the node clock, so staleness works in sim and wall
time alike), runs `step` on a timer and publishes the joint command in
ros2_control's forward-command convention plus a ControllerStatus every cycle.

    python -m lapcam_nodes.ibvs_rcm_controller --ros-args \
        --params-file config/robot.yaml --params-file config/camera.yaml \
        --params-file config/controller.yaml
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger

from lapcam_msgs.msg import CleaningState, ControllerStatus, DirectionCommand, ToolObservation
from lapcam_nodes import topics
from lapcam_nodes.common import (CAMERA_PARAMS, LATCHED_QOS, ROBOT_PARAMS, RELIABLE_QOS, SENSOR_QOS, declare, now_sec, resolve_path, run,
                                 set_realtime_priority)
from lapcam_nodes.core.controller import MODE_TRACKING, ControllerCore, param_defaults, params_from_flat
from lapcam_nodes.core.kinematics import ScopeKinematics
from sim.camera_model import CameraModel


class IbvsRcmControllerNode(Node):
    def __init__(self):
        super().__init__("ibvs_rcm_controller")
        p = declare(
            self,
            **ROBOT_PARAMS, **CAMERA_PARAMS,
            # controller (config/controller.yaml)
            **param_defaults(),
            realtime_priority=0, command_interface="velocity", command_topic=topics.VELOCITY_COMMAND,
            joint_states_topic=topics.JOINT_STATES, camera_info_topic=topics.CAMERA_INFO,
            tool_topic=topics.TOOL_TIP, direction_topic=topics.DIRECTION,
            voice_topic=topics.VOICE_OVERRIDE, voice_hold_topic=topics.VOICE_HOLD, estop_topic=topics.ESTOP,
            cleaning_topic=topics.CLEANING_STATE, status_topic=topics.CONTROLLER_STATUS,
        )
        self.params = p
        cam = CameraModel(p["width"], p["height"], p["vertical_fov_deg"], p["near_clip"], p["far_clip"])
        cp = params_from_flat({k: p[k] for k in param_defaults()}, resolve_path(p["urdf_path"]),
                              p["joint_names"])
        if p["command_interface"] not in ("velocity", "position"):
            raise ValueError("command_interface must be 'velocity' or 'position'")
        self.joint_names = list(p["joint_names"])
        kin = ScopeKinematics(str(resolve_path(p["urdf_path"])), self.joint_names, p["scope_base_frame"],
                              p["scope_tip_frame"], p["camera_frame"])
        self.core = ControllerCore(cp, kin, cam.K, (cam.width, cam.height), np.array(p["trocar_xyz"]),
                                   p["scope_length"], p["lambda_initial"])
        self.position_mode = p["command_interface"] == "position"
        self._last_logged: dict[str, float] = {}
        self.q_cmd: np.ndarray | None = None
        self.dt = 1.0 / cp.rate_hz

        self.cmd_pub = self.create_publisher(Float64MultiArray, p["command_topic"], RELIABLE_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, p["status_topic"], RELIABLE_QOS)
        self.create_subscription(JointState, p["joint_states_topic"], self.on_joint_state, SENSOR_QOS)
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_camera_info, SENSOR_QOS)
        self.create_subscription(ToolObservation, p["tool_topic"], self.on_tool, SENSOR_QOS)
        self.create_subscription(DirectionCommand, p["direction_topic"], self.on_direction, RELIABLE_QOS)
        self.create_subscription(DirectionCommand, p["voice_topic"], self.on_direction, RELIABLE_QOS)
        self.create_subscription(Bool, p["voice_hold_topic"], self.on_voice_hold, LATCHED_QOS)
        self.create_subscription(Bool, p["estop_topic"], self.on_estop, LATCHED_QOS)
        self.create_subscription(CleaningState, p["cleaning_topic"], self.on_cleaning, LATCHED_QOS)
        self.create_service(Trigger, topics.ESTOP_RESET, self.on_reset)
        self.create_timer(self.dt, self.on_timer)
        self.get_logger().info(set_realtime_priority(int(p["realtime_priority"])))
        self.get_logger().info(f"mode={cp.mode}, {cp.rate_hz:.0f} Hz, command {p['command_interface']} "
                               f"on {p['command_topic']}")

    # ----- inputs ----------------------------------------------------------------
    def _log_rejections(self):
        """Log each kind of rejection at most once a second (a flood must not hide others)."""
        now = time.monotonic()
        for why in self.core.rejections:
            kind = why.split(":", 1)[0]
            if now - self._last_logged.get(kind, -math.inf) >= 1.0:
                self._last_logged[kind] = now
                self.get_logger().warning(why)
        self.core.rejections.clear()

    def on_joint_state(self, msg: JointState):
        try:
            index = [list(msg.name).index(n) for n in self.joint_names]
            q = [msg.position[i] for i in index]
        except (ValueError, IndexError):
            self.core.rejections.append(f"joint_states rejected: names {list(msg.name)} lack {self.joint_names}")
            return self._log_rejections()
        self.core.set_joint_state(now_sec(self), self.joint_names, q)
        self._log_rejections()

    def on_camera_info(self, msg: CameraInfo):
        self.core.set_image(now_sec(self), msg.width, msg.height)
        self._log_rejections()

    def on_tool(self, msg: ToolObservation):
        self.core.set_tool(now_sec(self), msg.visible, msg.u, msg.v, msg.confidence, msg.depth)
        self._log_rejections()

    def on_voice_hold(self, msg: Bool):
        self.core.set_voice_stop(msg.data)
        self.get_logger().info("voice stop: holding" if msg.data else "voice resume")

    def on_direction(self, msg: DirectionCommand):
        self.core.set_direction(now_sec(self), msg.du, msg.dv, msg.dz, msg.source or "predictor",
                                float(msg.ttl), msg.strategy_name)
        self._log_rejections()

    def on_estop(self, msg: Bool):
        if msg.data:
            self.core.trigger_estop()
            self.get_logger().error("E-STOP received: holding until reset")

    def on_cleaning(self, msg: CleaningState):
        self.core.set_cleaning_state(msg.state, msg.lambda_target, msg.joint_target, msg.reason)
        self._log_rejections()

    def on_reset(self, _req, resp):
        resp.message = self.core.reset()
        resp.success = True
        self.get_logger().warning(resp.message)
        return resp

    # ----- cycle -----------------------------------------------------------------
    def on_timer(self):
        t0 = time.perf_counter()
        out = self.core.step(now_sec(self))
        compute_ms = 1e3 * (time.perf_counter() - t0)
        cmd = Float64MultiArray()
        if self.position_mode:
            # Position-streaming arms: integrate the filtered velocity from the measured pose.
            q = self.core.q if self.core.q is not None else None
            if q is None:
                return self._publish_status(out, compute_ms)
            if out.mode != MODE_TRACKING or self.q_cmd is None:
                self.q_cmd = q.copy()
            self.q_cmd = self.q_cmd + self.dt * out.qdot
            cmd.data = self.q_cmd.tolist()
        else:
            cmd.data = out.qdot.tolist()
        self.cmd_pub.publish(cmd)
        self._publish_status(out, compute_ms)

    def _publish_status(self, out, compute_ms: float):
        s = ControllerStatus()
        s.header.stamp = self.get_clock().now().to_msg()
        s.mode, s.reason, s.active_source = out.mode, out.reason, out.source
        s.feature = [float(x) for x in out.feature]
        s.feature_desired = [float(x) for x in out.feature_desired]
        s.lambda_ratio, s.lambda_desired = float(out.lam), float(out.lam_d)
        s.rcm_error_mm, s.tip_speed = float(out.rcm_error_mm), float(out.tip_speed)
        s.compute_ms, s.qp_ok, s.qp_max_violation = compute_ms, out.qp_ok, float(out.qp_max_violation)
        s.joint_velocity_cmd = out.qdot.tolist()
        self.status_pub.publish(s)
        if out.reason and out.mode != MODE_TRACKING:
            self.get_logger().info(f"holding: {out.reason}", throttle_duration_sec=2.0)


def main(args=None):
    return run(IbvsRcmControllerNode, args)


if __name__ == "__main__":
    main()
