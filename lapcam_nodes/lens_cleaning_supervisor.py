"""lens_cleaning_supervisor: view quality at camera rate, and the cleaning sequence.

Computes focus F, contrast C and contamination S_cont with the same functions the
offline parser uses (lapcam_nodes.core.view_quality) and publishes them. Mild fog
only holds the view as it is; severe fog or lens contamination that lasts runs the
extraction-watering-wiping sequence of lapcam_nodes.core.cleaning: store the pose,
retract along the shaft under the RCM, wait for the cleaning (confirmed by voice,
by the /lapcam/cleaning/confirm service, or a timeout), re-insert, restore the
stored pose, check that F and C recovered. Its CleaningState (latched) is what the
controller obeys while a sequence runs.

Latches: a FAILED sequence is released only by /lapcam/cleaning/acknowledge. A restarted
supervisor publishes no state until it has heard the controller's /diagnostics: if the
controller still obeys FAILED or an unfinished sequence, the new supervisor starts in
FAILED (the stored pose is lost with the old process), so a restart never releases a
hold. A surgeon's voice stop pauses the sequence (its timers stand still and nothing
starts); the controller holds the arm, and the sequence goes on after "resume".
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from lapcam_msgs.msg import CleaningState, ViewQuality
from lapcam_nodes import topics
from lapcam_nodes.common import (DIAGNOSTICS_TOPIC, ERROR, LATCHED_QOS, OK, RELIABLE_QOS, SENSOR_QOS, WARN, Health,
                                 RateMeter, declare, declare_params, diagnostic_values, now_sec, resolve_path, run)
from lapcam_nodes.core import cleaning as cl
from lapcam_nodes.core.lens_cleaning import CleaningOutput, LensCleaningCore
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.view_quality import ViewQualityParams
from lapcam_nodes.description import RobotConfig
from lapcam_nodes.image_codec import image_to_rgb


class LensCleaningSupervisor(Node):
    def __init__(self):
        super().__init__("lens_cleaning_supervisor")
        robot = declare_params(self, RobotConfig)
        cleaning = replace(declare_params(self, cl.CleaningParams), scope_length_m=robot.scope_length)
        quality = declare_params(self, ViewQualityParams, "view_quality.")
        p = declare(
            self, update_rate=20.0, image_topic=topics.IMAGE, joint_states_topic=topics.JOINT_STATES,
            quality_topic=topics.VIEW_QUALITY, state_topic=topics.CLEANING_STATE,
            request_topic=topics.CLEANING_REQUEST, voice_hold_topic=topics.VOICE_HOLD,
            controller_name="/ibvs_rcm_controller")
        kin = ScopeKinematics(str(resolve_path(robot.urdf_path)), robot.joint_names, robot.scope_base_frame,
                              robot.scope_tip_frame, robot.camera_frame)
        self.core = LensCleaningCore(cleaning, kin, robot.trocar_xyz, quality)
        self.sup = self.core.sup
        self.joint_names = list(robot.joint_names)
        self.q: np.ndarray | None = None
        self.confirmed = False
        self.last_state = -1
        self.quality_pub = self.create_publisher(ViewQuality, p["quality_topic"], SENSOR_QOS)
        self.state_pub = self.create_publisher(CleaningState, p["state_topic"], LATCHED_QOS)
        self.create_subscription(Image, p["image_topic"], self.on_image, SENSOR_QOS)
        self.create_subscription(JointState, p["joint_states_topic"], self.on_joints, SENSOR_QOS)
        self.create_subscription(String, p["request_topic"], self.on_request, RELIABLE_QOS)
        self.create_subscription(Bool, p["voice_hold_topic"], self.on_voice_hold, LATCHED_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.on_diagnostics, 10)
        self.controller_name = p["controller_name"]
        self.recovered = False             # nothing is published before the controller has been heard
        self.voice_stop = False
        self.paused_s = 0.0                # time spent paused by a voice stop (the sequence's clock skips it)
        self._last_tick: float | None = None
        self.frames = RateMeter()
        self.create_service(Trigger, topics.CLEANING_CONFIRM, self.on_confirm)
        self.create_service(Trigger, topics.CLEANING_ACK, self.on_ack)
        self.create_timer(1.0 / p["update_rate"], self.on_timer)
        # Re-announce the state on the wall clock too, so a late joiner is never left guessing.
        self.create_timer(1.0, self.publish_state, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.out = CleaningOutput(cl.IDLE, "starting", 0.0, math.nan, None, False)
        self.last_quality = None
        Health(self, self.report)

    def on_diagnostics(self, msg: DiagnosticArray):
        values = diagnostic_values(msg, self.controller_name)
        if values is None or self.recovered:
            return
        self.recovered = True
        obeyed = int(values.get("cleaning_state", "0"))
        if obeyed != cl.IDLE:
            why = (f"supervisor restarted while the controller obeyed {cl.STATE_NAMES.get(obeyed, obeyed)}; "
                   "acknowledge to continue")
            self.core.sup.recover_failed(why, now_sec(self))
            self.out = CleaningOutput(cl.FAILED, why, 0.0, math.nan, None, True)
            self.get_logger().error(f"cleaning: FAILED: {why}")
        self.publish_state()

    def on_voice_hold(self, msg: Bool):
        self.voice_stop = bool(msg.data)

    def on_image(self, msg: Image):
        try:
            s = self.core.observe(image_to_rgb(msg), now_sec(self))
        except ValueError as e:
            self.get_logger().warning(f"frame rejected: {e}", throttle_duration_sec=1.0)
            return
        self.frames.tick()
        self.last_quality = s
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
        now = now_sec(self)
        dt = 0.0 if self._last_tick is None else max(0.0, now - self._last_tick)
        self._last_tick = now
        if self.voice_stop:
            self.paused_s += dt                # the surgeon's stop: nothing advances or starts
        elif self.q is not None and self.recovered:
            self._update(now)
        if self.core.state != cl.IDLE:
            self.publish_state()               # re-announced while active: the controller holds if it stops

    def _update(self, now: float):
        self.out = self.core.update(now - self.paused_s, self.q, self.confirmed)
        if self.core.state != cl.WAITING:
            self.confirmed = False
        if self.out.transition or self.core.state != self.last_state:
            self.get_logger().info(f"cleaning: {self.out.state_name}: {self.out.reason}")
            if self.core.state == cl.IDLE:
                self.publish_state()
        self.last_state = self.core.state

    def report(self):
        state = cl.STATE_NAMES[self.core.state]
        level = ERROR if self.core.state == cl.FAILED else (WARN if self.core.state != cl.IDLE or self.voice_stop
                                                            or not self.recovered else OK)
        vq = self.last_quality
        msg = f"{state}: {self.out.reason}" if self.recovered else "waiting for the controller (state not published)"
        return level, msg, dict(state=state, paused_by_voice_stop=self.voice_stop, paused_s=f"{self.paused_s:.1f}",
                                frame_rate_hz=f"{self.frames.rate():.1f}",
                                contamination=f"{vq.contamination:.3f}" if vq else "", level=int(vq.level) if vq else "")

    def publish_state(self):
        if not self.recovered:
            return                             # start-up publishes nothing that could release a hold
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
