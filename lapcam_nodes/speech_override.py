"""speech_override: surgeon commands as text -> direction override, stop/resume, cleaning.

Text arrives on /lapcam/voice/text (std_msgs/String) from a person, a script
(`scripts/say.sh "closer"`) or a speech recogniser. It is parsed by the closed
vocabulary of lapcam_nodes.core.voice_commands (table in its docstring and the
README). Directions go to the controller as DirectionCommand(source=voice) with a
time-to-live; "stop" latches /lapcam/voice/hold until "resume"; "clean the lens"
requests (or, while the supervisor waits, confirms) a lens cleaning. Every input
gets an answer on /lapcam/voice/feedback; rejected text never reaches the controller.

Only the surgeon's resume releases a stop: this node publishes nothing on the hold topic
at start-up (a restarted node must not cancel a standing stop), and it recovers a stop
the controller still holds from the controller's /diagnostics, so the latched hold
survives a restart of either node.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Bool, String

from lapcam_msgs.msg import DirectionCommand
from lapcam_nodes import topics
from lapcam_nodes.common import (DIAGNOSTICS_TOPIC, LATCHED_QOS, OK, RELIABLE_QOS, WARN, Health, declare, declare_params,
                                 diagnostic_values, run)
from lapcam_nodes.core.voice_commands import VoiceCommand, VoiceParams, parse_command


class SpeechOverride(Node):
    def __init__(self):
        super().__init__("speech_override")
        self.params = declare_params(self, VoiceParams)
        p = declare(self, text_topic=topics.VOICE_TEXT,
                    override_topic=topics.VOICE_OVERRIDE, hold_topic=topics.VOICE_HOLD,
                    feedback_topic=topics.VOICE_FEEDBACK, cleaning_request_topic=topics.CLEANING_REQUEST,
                    controller_name="/ibvs_rcm_controller")
        self.dir_pub = self.create_publisher(DirectionCommand, p["override_topic"], RELIABLE_QOS)
        self.hold_pub = self.create_publisher(Bool, p["hold_topic"], LATCHED_QOS)
        self.feedback_pub = self.create_publisher(String, p["feedback_topic"], RELIABLE_QOS)
        self.clean_pub = self.create_publisher(String, p["cleaning_request_topic"], RELIABLE_QOS)
        self.create_subscription(String, p["text_topic"], self.on_text, RELIABLE_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self.on_diagnostics, 10)
        self.controller_name = p["controller_name"]
        self.hold: bool | None = None      # None: nothing said since start-up (nothing published)
        self.counts = {"accepted": 0, "rejected": 0}
        self.last = ""
        Health(self, self.report)

    def on_diagnostics(self, msg: DiagnosticArray):
        """Re-latch a stop the controller still holds (this node was restarted)."""
        values = diagnostic_values(msg, self.controller_name)
        if values is None or self.hold is not None:
            return
        if values.get("voice_stop") == "True":
            self.hold = True
            self.hold_pub.publish(Bool(data=True))
            self.get_logger().warning("recovered a standing voice stop from the controller: say 'resume' to release")
        else:
            self.hold = False          # nothing to recover; from now on only commands change it

    def report(self):
        held = {None: "unknown (controller not heard yet)", True: "stop", False: "none"}[self.hold]
        return (WARN if self.hold else OK), f"hold: {held}", dict(self.counts, hold=held, last=self.last)

    def answer(self, text: str):
        self.feedback_pub.publish(String(data=text))

    def on_text(self, msg: String):
        cmd = parse_command(msg.data, self.params)
        if not isinstance(cmd, VoiceCommand):
            self.counts["rejected"] += 1
            self.get_logger().warning(f"voice rejected: {cmd.reason} (text {cmd.text!r})")
            return self.answer(f"rejected: {cmd.reason}")
        self.counts["accepted"] += 1
        self.last = f"{cmd.kind}: {cmd.text}"
        if cmd.kind == "direction":
            out = DirectionCommand(du=cmd.du, dv=cmd.dv, dz=cmd.dz, source=DirectionCommand.SOURCE_VOICE,
                                   strategy_id=255, strategy_name=f"voice: {cmd.text}", ttl=float(cmd.ttl_s))
            out.header.stamp = self.get_clock().now().to_msg()
            self.dir_pub.publish(out)
        elif cmd.kind in ("stop", "resume"):
            self.hold = cmd.kind == "stop"
            self.hold_pub.publish(Bool(data=self.hold))
        elif cmd.kind == "clean":
            self.clean_pub.publish(String(data=f"voice: {cmd.text}"))
        self.get_logger().info(f"voice {cmd.kind}: {cmd.text!r}")
        self.answer(f"ok: {cmd.kind} ({cmd.text})")


def main(args=None):
    return run(SpeechOverride, args)


if __name__ == "__main__":
    main()
