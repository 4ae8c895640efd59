"""speech_override: surgeon commands as text -> direction override, stop/resume, cleaning.

Text arrives on /lapcam/voice/text (std_msgs/String) from a person, a script
(`scripts/say.sh "closer"`) or a speech recogniser. It is parsed by the closed
vocabulary of lapcam_nodes.core.voice_commands (table in its docstring and the
README). Directions go to the controller as DirectionCommand(source=voice) with a
time-to-live; "stop" latches /lapcam/voice/hold until "resume"; "clean the lens"
requests (or, while the supervisor waits, confirms) a lens cleaning. Every input
gets an answer on /lapcam/voice/feedback; rejected text never reaches the controller.
"""
from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Bool, String

from lapcam_msgs.msg import DirectionCommand
from lapcam_nodes import topics
from lapcam_nodes.common import LATCHED_QOS, RELIABLE_QOS, declare, run
from lapcam_nodes.core.voice_commands import VoiceCommand, VoiceParams, parse_command


class SpeechOverride(Node):
    def __init__(self):
        super().__init__("speech_override")
        p = declare(self, direction_ttl_s=2.0, max_len=80, text_topic=topics.VOICE_TEXT,
                    override_topic=topics.VOICE_OVERRIDE, hold_topic=topics.VOICE_HOLD,
                    feedback_topic=topics.VOICE_FEEDBACK, cleaning_request_topic=topics.CLEANING_REQUEST)
        self.params = VoiceParams(direction_ttl_s=p["direction_ttl_s"], max_len=int(p["max_len"]))
        self.dir_pub = self.create_publisher(DirectionCommand, p["override_topic"], RELIABLE_QOS)
        self.hold_pub = self.create_publisher(Bool, p["hold_topic"], LATCHED_QOS)
        self.feedback_pub = self.create_publisher(String, p["feedback_topic"], RELIABLE_QOS)
        self.clean_pub = self.create_publisher(String, p["cleaning_request_topic"], RELIABLE_QOS)
        self.create_subscription(String, p["text_topic"], self.on_text, RELIABLE_QOS)
        self.hold_pub.publish(Bool(data=False))

    def answer(self, text: str):
        self.feedback_pub.publish(String(data=text))

    def on_text(self, msg: String):
        cmd = parse_command(msg.data, self.params)
        if not isinstance(cmd, VoiceCommand):
            self.get_logger().warning(f"voice rejected: {cmd.reason} (text {cmd.text!r})")
            return self.answer(f"rejected: {cmd.reason}")
        if cmd.kind == "direction":
            out = DirectionCommand(du=cmd.du, dv=cmd.dv, dz=cmd.dz, source=DirectionCommand.SOURCE_VOICE,
                                   strategy_id=255, strategy_name=f"voice: {cmd.text}", ttl=float(cmd.ttl_s))
            out.header.stamp = self.get_clock().now().to_msg()
            self.dir_pub.publish(out)
        elif cmd.kind in ("stop", "resume"):
            self.hold_pub.publish(Bool(data=cmd.kind == "stop"))
        elif cmd.kind == "clean":
            self.clean_pub.publish(String(data=f"voice: {cmd.text}"))
        self.get_logger().info(f"voice {cmd.kind}: {cmd.text!r}")
        self.answer(f"ok: {cmd.kind} ({cmd.text})")


def main(args=None):
    return run(SpeechOverride, args)


if __name__ == "__main__":
    main()
