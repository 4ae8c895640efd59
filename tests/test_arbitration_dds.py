"""Arbitration end to end over DDS, with the real speech_override and controller processes:
e-stop > voice stop > cleaning sequence > voice direction > predictor > hold. Malformed
voice text is answered with a rejection and never changes what the arm does."""
from __future__ import annotations

import os

import pytest

from dds_utils import NodeProcess, wait_until
from test_controller_dds import FakeRig

pytestmark = [pytest.mark.dds, pytest.mark.timeout(240)]


@pytest.fixture
def stack(tmp_path):
    env = dict(os.environ)
    ctl = NodeProcess.module(
        "lapcam_nodes.ibvs_rcm_controller",
        ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
         "--params-file", "config/controller.yaml", "-p", "mode:=predictor",
         "-p", "joint_state_timeout:=0.5"], env, tmp_path, "controller")
    speech = NodeProcess.module("lapcam_nodes.speech_override", ["--params-file", "config/speech.yaml"], env,
                                tmp_path, "speech")
    yield ctl, speech
    for p in (speech, ctl):
        p.stop()


def test_arbitration_order(stack, ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String

    from lapcam_msgs.msg import CleaningState, ControllerStatus, DirectionCommand
    from lapcam_nodes import topics
    from lapcam_nodes.common import LATCHED_QOS, RELIABLE_QOS, diagnostic_values

    ctl, speech = stack
    ctx, ex = ros_context
    rig = FakeRig(ctx, ex)
    n = rig.node
    say_pub = n.create_publisher(String, topics.VOICE_TEXT, RELIABLE_QOS)
    dir_pub = n.create_publisher(DirectionCommand, topics.DIRECTION, RELIABLE_QOS)
    clean_pub = n.create_publisher(CleaningState, topics.CLEANING_STATE, LATCHED_QOS)
    cleaning = {"state": None}
    # like the real supervisor, re-announce an active state (the controller holds when it stops)
    n.create_timer(0.1, lambda: cleaning["state"] is not None and clean_pub.publish(cleaning["state"]))
    feedback: list[str] = []
    n.create_subscription(String, topics.VOICE_FEEDBACK, lambda m: feedback.append(m.data), RELIABLE_QOS)
    predictor = {"on": False}

    def predict():
        if predictor["on"]:
            m = DirectionCommand(du=1, source=DirectionCommand.SOURCE_PREDICTOR, strategy_name="horizontal tracking")
            m.header.stamp = n.get_clock().now().to_msg()
            dir_pub.publish(m)

    n.create_timer(0.1, predict)

    def say(text: str) -> str:
        k = len(feedback)
        wait_until(n, ex, lambda: say_pub.get_subscription_count() > 0, 30, "speech_override")
        say_pub.publish(String(data=text))
        wait_until(n, ex, lambda: len(feedback) > k, 10, f"an answer to {text!r}")
        return feedback[k]

    rig.wait_connected(ctl)

    def linked(topic, pub_node, sub_node):
        return (pub_node in {i.node_name for i in n.get_publishers_info_by_topic(topic)}
                and sub_node in {i.node_name for i in n.get_subscriptions_info_by_topic(topic)})

    wait_until(n, ex, lambda: linked(topics.VOICE_OVERRIDE, "speech_override", "ibvs_rcm_controller")
               and linked(topics.VOICE_HOLD, "speech_override", "ibvs_rcm_controller"), 30,
               "speech_override and the controller to appear in the graph")
    rig.wait_status(lambda s: s.reason == "no fresh direction command", 30, "hold without a direction")

    predictor["on"] = True
    rig.wait_status(lambda s: s.active_source == "predictor", 10, "predictor in control")

    # The first command can go out before the controller has matched the speech node's
    # publisher (discovery between two other processes, on a loaded machine): say it again.
    for _ in range(10):
        assert say("go left").startswith("ok")
        try:
            s = rig.wait_status(lambda s: s.active_source == "voice", 2, "voice over predictor")
            break
        except AssertionError:
            continue
    else:
        raise AssertionError(f"voice never took over (log: {ctl.log()[-1500:]})")
    assert s.feature_desired[0] == pytest.approx(s.feature[0] + 40.0)   # view left: feature moves right

    for junk in ("left right", "don't move", "\x00closer", "x" * 200, "two steps left", "hello"):
        assert say(junk).startswith("rejected")

    assert say("stop").startswith("ok")
    rig.wait_status(lambda s: s.reason.startswith("voice stop"), 10, "voice stop over voice and predictor")

    # The surgeon's stop outranks an automatic cleaning: the arm holds until resume, then the
    # sequence goes on. (The controller reports the cleaning state it was given on /diagnostics.)
    retract = CleaningState(state=CleaningState.RETRACTING, reason="test", lambda_target=0.9)
    cleaning["state"] = retract
    diag = []
    n.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 10)
    wait_until(n, ex, lambda: any((diagnostic_values(d, "/ibvs_rcm_controller") or {}).get("cleaning_state") == "1"
                                  for d in diag), 10, "the controller to have the cleaning state")
    rig.wait_status(lambda s: s.reason.startswith("voice stop"), 10, "voice stop over cleaning")
    assert say("resume").startswith("ok")
    rig.wait_status(lambda s: s.mode == ControllerStatus.MODE_CLEANING and s.active_source == "cleaning", 10,
                    "cleaning after resume")

    rig.estop_pub.publish(rig.Bool(data=True))
    rig.wait_status(lambda s: s.mode == ControllerStatus.MODE_ESTOP, 10, "e-stop over cleaning")
    rig.estop_pub.publish(rig.Bool(data=False))
    for _ in range(20):   # the release may reach the controller after the reset request: retry
        fut = rig.reset_client.call_async(rig.Trigger.Request())
        wait_until(n, ex, fut.done, 10, "reset")
        if fut.result().success:
            break
        assert "still reads pressed" in fut.result().message
        ex.spin_once(timeout_sec=0.1)
    rig.wait_status(lambda s: s.mode == ControllerStatus.MODE_CLEANING, 10, "cleaning again after reset")

    assert say("stop").startswith("ok")
    rig.wait_status(lambda s: s.reason.startswith("voice stop"), 10, "voice stop during the cleaning")
    cleaning["state"] = CleaningState(state=CleaningState.IDLE, reason="done", lambda_target=float("nan"))
    rig.wait_status(lambda s: s.reason.startswith("voice stop"), 10, "voice stop after the cleaning")
    assert say("resume").startswith("ok")
    rig.wait_status(lambda s: s.active_source == "predictor", 10, "predictor after resume")

    predictor["on"] = False
    rig.wait_status(lambda s: s.reason == "no fresh direction command", 10, "hold when the predictor stops")
    assert rig.next_commands_zero()
    rig.node.destroy_node()
