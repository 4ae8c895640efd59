"""lens_cleaning_supervisor: view quality at camera rate, and the cleaning sequence.

Computes focus F, contrast C and contamination S_cont with the same functions the
offline parser uses (lapcam_nodes.core.view_quality) and publishes them. Mild fog
only holds the view as it is; severe fog or lens contamination that lasts runs the
extraction-watering-wiping sequence of lapcam_nodes.core.cleaning: store the pose,
retract along the shaft under the RCM, wait for the cleaning (confirmed by voice,
by the /lapcam/cleaning/confirm service, or a timeout), re-insert, restore the
stored pose, check that F and C recovered. Its CleaningState (latched) is what the
controller obeys while a sequence runs.
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from lapcam_msgs.msg import CleaningState, ViewQuality
from lapcam_nodes import topics
from lapcam_nodes.common import ROBOT_PARAMS, LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS, declare, now_sec, resolve_path, run
from lapcam_nodes.core import cleaning as cl
from lapcam_nodes.core.lens_cleaning import CleaningOutput, LensCleaningCore
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.view_quality import ViewQualityParams
from lapcam_nodes.image_codec import image_to_rgb


class LensCleaningSupervisor(Node):
    def __init__(self):
        super().__init__("lens_cleaning_supervisor")
        d = cl.CleaningParams()
        p = declare(
            self,
            **ROBOT_PARAMS,
            trigger_hold_s=d.trigger_hold_s, retract_lambda=d.retract_lambda,
            retract_tolerance=d.retract_tolerance, wait_timeout_s=d.wait_timeout_s,
            restore_pos_tol_m=d.restore_pos_tol_m, restore_ang_tol_deg=d.restore_ang_tol_deg,
            verify_s=d.verify_s, verify_timeout_s=d.verify_timeout_s, max_attempts=d.max_attempts,
            update_rate=20.0, image_topic=topics.IMAGE, joint_states_topic=topics.JOINT_STATES,
            quality_topic=topics.VIEW_QUALITY, state_topic=topics.CLEANING_STATE,
            request_topic=topics.CLEANING_REQUEST)
        kin = ScopeKinematics(str(resolve_path(p["urdf_path"])), p["joint_names"], p["scope_base_frame"],
                              p["scope_tip_frame"], p["camera_frame"])
        self.core = LensCleaningCore(cl.CleaningParams(
            trigger_hold_s=p["trigger_hold_s"], retract_lambda=p["retract_lambda"],
            retract_tolerance=p["retract_tolerance"], wait_timeout_s=p["wait_timeout_s"],
            scope_length_m=p["scope_length"], restore_pos_tol_m=p["restore_pos_tol_m"],
            restore_ang_tol_deg=p["restore_ang_tol_deg"], verify_s=p["verify_s"],
            verify_timeout_s=p["verify_timeout_s"], max_attempts=int(p["max_attempts"])), kin, p["trocar_xyz"],
            ViewQualityParams())
        self.sup = self.core.sup
        self.joint_names = list(p["joint_names"])
        self.q: np.ndarray | None = None
        self.confirmed = False
        self.last_state = -1
        self.quality_pub = self.create_publisher(ViewQuality, p["quality_topic"], SENSOR_QOS)
        self.state_pub = self.create_publisher(CleaningState, p["state_topic"], LATCHED_QOS)
        self.create_subscription(Image, p["image_topic"], self.on_image, SENSOR_QOS)
        self.create_subscription(JointState, p["joint_states_topic"], self.on_joints, SENSOR_QOS)
        self.create_subscription(String, p["request_topic"], self.on_request, RELIABLE_QOS)
        self.create_service(Trigger, topics.CLEANING_CONFIRM, self.on_confirm)
        self.create_service(Trigger, topics.CLEANING_ACK, self.on_ack)
        self.create_timer(1.0 / p["update_rate"], self.on_timer)
        # Re-announce the state on the wall clock too, so a late joiner is never left guessing.
        self.create_timer(1.0, self.publish_state, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.out = CleaningOutput(cl.IDLE, "starting", 0.0, math.nan, None, False)
        self.publish_state()

    def on_image(self, msg: Image):
        try:
            s = self.core.observe(image_to_rgb(msg), now_sec(self))
        except ValueError as e:
            self.get_logger().warning(f"frame rejected: {e}", throttle_duration_sec=1.0)
            return
        q = ViewQuality(focus=float(s.focus), contrast=float(s.contrast), contamination=float(s.contamination),
                        level=int(s.level), reason=s.reason)
        q.header = msg.header
        self.quality_pub.publish(q)

    def on_joints(self, msg: JointState):
        try:
            q = np.array([msg.position[list(msg.name).index(n)] for n in self.joint_names], dtype=float)
        except (ValueError, IndexError):
            return
        if np.all(np.isfinite(q)):
            self.q = q

    def on_request(self, msg: String):
        if self.sup.state == cl.WAITING:
            self.confirmed = True
            self.get_logger().info(f"cleaning confirmed ({msg.data})")
        else:
            self.get_logger().info(f"cleaning request ({msg.data}): {self.sup.request(msg.data)}")

    def on_confirm(self, _req, resp):
        resp.success = self.sup.state == cl.WAITING
        self.confirmed |= resp.success
        resp.message = "confirmed" if resp.success else f"not waiting ({cl.STATE_NAMES[self.sup.state]})"
        return resp

    def on_ack(self, _req, resp):
        resp.message = self.sup.acknowledge(now_sec(self))
        resp.success = resp.message == "IDLE"
        return resp

    def on_timer(self):
        if self.q is None:
            return
        self.out = self.core.update(now_sec(self), self.q, self.confirmed)
        if self.core.state != cl.WAITING:
            self.confirmed = False
        if self.out.transition or self.core.state != self.last_state:
            self.get_logger().info(f"cleaning: {self.out.state_name}: {self.out.reason}")
            self.publish_state()
        self.last_state = self.core.state

    def publish_state(self):
        o = self.out
        m = CleaningState(state=o.state, reason=o.reason, elapsed=o.elapsed, lambda_target=o.lambda_target)
        m.header.stamp = self.get_clock().now().to_msg()
        if o.joint_target is not None:
            m.joint_target = o.joint_target.tolist()
        self.state_pub.publish(m)


def main(args=None):
    return run(LensCleaningSupervisor, args)


if __name__ == "__main__":
    main()
