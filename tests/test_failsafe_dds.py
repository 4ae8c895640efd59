"""Fail-safe behaviour over real DDS with real node processes: the controller brakes to rest
and sends zero when stopped, holds are owned (a restarted speech_override or supervisor
keeps them), a message cannot claim voice priority, a direction flood is rate-limited, a
rewound /clock holds and resynchronises, and the command watchdog brakes when commands stop.
Every wait is for the state checked, never a fixed sleep."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from dds_utils import NodeProcess, wait_until
from test_controller_dds import FakeRig, rig  # noqa: F401 (the rig fixture)

pytestmark = [pytest.mark.dds, pytest.mark.timeout(240)]
A_DT = 2.0 * 0.01          # config/controller.yaml limits.qddot_max x the control period
CTL_ARGS = ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
            "--params-file", "config/controller.yaml", "-p", "joint_state_timeout:=0.5"]


def controller(tmp_path, *extra, name="controller"):
    return NodeProcess.module("lapcam_nodes.ibvs_rcm_controller", CTL_ARGS + list(extra), dict(os.environ),
                              tmp_path, name)


@pytest.fixture
def procs():
    started: list[NodeProcess] = []
    yield started
    for p in reversed(started):
        p.stop()


def diagnostics(rig):
    from diagnostic_msgs.msg import DiagnosticArray

    seen: list = []
    rig.node.create_subscription(DiagnosticArray, "/diagnostics", seen.append, 50)
    return seen


def reported(seen, name, key, value) -> bool:
    from lapcam_nodes.common import diagnostic_values

    return any((diagnostic_values(d, name) or {}).get(key) == value for d in seen)


def test_sigterm_brakes_to_rest_within_the_limit_then_sends_zero(tmp_path, procs, rig):
    ctl = controller(tmp_path, "-p", "mode:=baseline")
    procs.append(ctl)
    rig.tool_uv = (600.0, 440.0)                # far off-centre: the controller commands speed
    rig.wait_connected(ctl)
    wait_until(rig.node, rig.ex, lambda: rig.commands and np.abs(rig.commands[-1]).max() > 5 * A_DT, 30,
               "a fast joint velocity command")
    k = len(rig.commands)
    os.killpg(ctl.proc.pid, signal.SIGTERM)
    wait_until(rig.node, rig.ex, lambda: not ctl.alive(), 20, "the controller to exit")
    for _ in range(20):                         # drain what is still in flight
        rig.ex.spin_once(timeout_sec=0.05)
    after = np.array(rig.commands[k - 1:])
    assert ctl.proc.returncode == 0, ctl.log()[-2000:]
    assert not after[-1].any(), "the last command must be zero"
    assert len(after) > 3, "a stop from speed is a ramp"
    assert np.abs(np.diff(after, axis=0)).max() <= A_DT + 1e-9, "braking broke the acceleration limit"


def test_predictor_topic_cannot_claim_voice_priority_and_a_flood_is_limited(tmp_path, procs, rig):
    from lapcam_msgs.msg import DirectionCommand
    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS, diagnostic_values

    ctl = controller(tmp_path, "-p", "mode:=predictor")
    procs.append(ctl)
    seen = diagnostics(rig)
    pub = rig.node.create_publisher(DirectionCommand, topics.DIRECTION, RELIABLE_QOS)
    rig.wait_connected(ctl)
    wait_until(rig.node, rig.ex, lambda: pub.get_subscription_count() > 0, 30, "the controller on the predictor topic")
    claim = DirectionCommand(du=1, source="voice", strategy_name="I am the surgeon", ttl=1.0)
    pub.publish(claim)
    s = rig.wait_status(lambda s: s.mode == 1, 10, "the command executed")
    assert s.active_source == "predictor"       # the topic, not the field, sets the priority

    n0 = len(rig.status)
    t_end = time.monotonic() + 3.0               # a stream far above 50 commands/s, for 3 s
    while time.monotonic() < t_end:
        for _ in range(10):
            pub.publish(claim)
        rig.ex.spin_once(timeout_sec=0.001)
    wait_until(rig.node, rig.ex, lambda: any(int((diagnostic_values(d, "/ibvs_rcm_controller") or {})
                                                 .get("dropped_predictor", "0")) > 0 for d in seen),
               30, f"the flood counted as dropped ({[diagnostic_values(d, '/ibvs_rcm_controller') for d in seen[-1:]]}, "
               f"{len(seen)})")
    assert "direction flood" in ctl.log()
    wait_until(rig.node, rig.ex, lambda: len(rig.status) > n0 + 100, 20, "the loop still cycling")


def test_restarted_speech_override_keeps_the_standing_stop(tmp_path, procs, rig):
    from std_msgs.msg import String

    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS

    ctl = controller(tmp_path, "-p", "mode:=baseline")
    speech = NodeProcess.module("lapcam_nodes.speech_override", ["--params-file", "config/speech.yaml"],
                                dict(os.environ), tmp_path, "speech")
    procs += [ctl, speech]
    seen = diagnostics(rig)
    say = rig.node.create_publisher(String, topics.VOICE_TEXT, RELIABLE_QOS)
    rig.wait_connected(ctl)
    rig.wait_status(lambda s: s.mode == 1, 30, "tracking")
    for _ in range(20):   # the controller may match speech_override's hold publisher late: say it again
        wait_until(rig.node, rig.ex, lambda: say.get_subscription_count() > 0, 30, "speech_override")
        say.publish(String(data="stop"))
        try:
            rig.wait_status(lambda s: s.reason.startswith("voice stop"), 2, "voice stop")
            break
        except AssertionError:
            continue
    os.killpg(speech.proc.pid, signal.SIGKILL)
    speech.stop()
    k = len(rig.status)
    speech2 = NodeProcess.module("lapcam_nodes.speech_override", ["--params-file", "config/speech.yaml"],
                                 dict(os.environ), tmp_path, "speech2")
    procs.append(speech2)
    wait_until(rig.node, rig.ex, lambda: reported(seen, "/speech_override", "hold", "stop"), 30,
               f"the new speech_override to recover the stop (log: {speech2.log()[-1000:]})")
    wait_until(rig.node, rig.ex, lambda: len(rig.status) > k + 100, 10, "100 more cycles")
    # The rig's image timer runs only while this process spins, so a cycle may hold for a stale
    # image first (a hold too); what must never appear is motion, or any other reason.
    window = rig.status[k:]
    assert all(s.reason.startswith("voice stop") or s.reason in ("image stale", "joint_states stale")
               for s in window), {s.reason for s in window}
    assert all(s.mode != 1 for s in window), "the arm tracked while the stop stood"
    rig.wait_status(lambda s: s.reason.startswith("voice stop"), 5, "the stop still standing")
    for _ in range(20):
        say.publish(String(data="resume"))
        try:
            rig.wait_status(lambda s: s.mode == 1, 2, "tracking after the surgeon's resume")
            break
        except AssertionError:
            continue
    else:
        raise AssertionError("resume was never heard")


def test_restarted_supervisor_keeps_a_failed_cleaning_until_acknowledged(tmp_path, procs, rig):
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from lapcam_msgs.msg import CleaningState
    from lapcam_nodes import topics
    from lapcam_nodes.common import LATCHED_QOS, RELIABLE_QOS

    sup_args = ["--params-file", "config/robot.yaml", "--params-file", "config/supervisor.yaml",
                "-p", "retract_timeout_s:=1.0"]     # the rig's arm never moves: the retraction fails
    ctl = controller(tmp_path, "-p", "mode:=baseline")
    sup = NodeProcess.module("lapcam_nodes.lens_cleaning_supervisor", sup_args, dict(os.environ), tmp_path, "sup")
    procs += [ctl, sup]
    states: list = []
    rig.node.create_subscription(CleaningState, topics.CLEANING_STATE, states.append, LATCHED_QOS)
    req = rig.node.create_publisher(String, topics.CLEANING_REQUEST, RELIABLE_QOS)
    rig.wait_connected(ctl)
    wait_until(rig.node, rig.ex, lambda: states and states[-1].state == CleaningState.IDLE, 30,
               f"the supervisor's IDLE (log: {sup.log()[-1000:]})")
    req.publish(String(data="test: clean"))
    wait_until(rig.node, rig.ex, lambda: states[-1].state == CleaningState.FAILED, 30, "FAILED")
    rig.wait_status(lambda s: s.reason.startswith("cleaning failed"), 10, "the controller holding on FAILED")

    os.killpg(sup.proc.pid, signal.SIGKILL)
    sup.stop()
    k, n_states = len(rig.status), len(states)
    sup2 = NodeProcess.module("lapcam_nodes.lens_cleaning_supervisor", sup_args, dict(os.environ), tmp_path, "sup2")
    procs.append(sup2)
    wait_until(rig.node, rig.ex, lambda: len(states) > n_states, 30,
               f"the new supervisor's state (log: {sup2.log()[-1000:]})")
    assert all(m.state == CleaningState.FAILED for m in states[n_states:]), [m.state for m in states[n_states:]]
    assert "restarted" in states[-1].reason
    # held throughout: on the dead supervisor's FAILED, then "cleaning supervisor silent", then on the
    # new supervisor's FAILED (a starved test rig can add "image stale": also a hold)
    assert all(s.mode != 1 for s in rig.status[k:]), {s.reason for s in rig.status[k:]}

    ack = rig.node.create_client(Trigger, topics.CLEANING_ACK)
    assert ack.wait_for_service(timeout_sec=20)
    fut = ack.call_async(Trigger.Request())
    wait_until(rig.node, rig.ex, fut.done, 10, "acknowledge")
    assert fut.result().success
    rig.wait_status(lambda s: s.mode == 1, 20, "tracking after the acknowledge")


def test_rewound_clock_holds_and_resynchronises(tmp_path, procs, rig):
    from rosgraph_msgs.msg import Clock

    ctl = controller(tmp_path, "-p", "mode:=baseline", "-p", "use_sim_time:=true")
    procs.append(ctl)
    clock_pub = rig.node.create_publisher(Clock, "/clock", 10)
    sim = {"t": 100.0}

    def tick():
        sim["t"] += 0.01
        ns = int(sim["t"] * 1e9)
        m = Clock()
        m.clock.sec, m.clock.nanosec = ns // 10**9, ns % 10**9
        clock_pub.publish(m)

    rig.node.create_timer(0.01, tick)
    seen = diagnostics(rig)
    rig.wait_connected(ctl)
    rig.wait_status(lambda s: s.mode == 1, 30, "tracking on simulated time")
    sim["t"] = 50.0                               # a looping bag rewinds /clock
    rig.wait_status(lambda s: s.mode == 0 and s.reason.startswith("resynchronising (clock went back"), 10,
                    "hold on the rewound clock")
    rig.wait_status(lambda s: s.mode == 1, 10, "tracking again on fresh input")
    wait_until(rig.node, rig.ex, lambda: reported(seen, "/ibvs_rcm_controller", "clock_jumps", "1"), 10,
               "the jump on /diagnostics")
    # on sim time the cycle is a ROS timer (it follows /clock), not the wall-clock deadline thread
    assert reported(seen, "/ibvs_rcm_controller", "loop", "ROS timer (sim time: follows /clock)"), \
        [diag(d) for d in seen[-1:]]


def diag(d) -> dict:
    from lapcam_nodes.common import diagnostic_values

    return diagnostic_values(d, "/ibvs_rcm_controller") or {}


def test_wall_time_cycle_runs_on_its_deadline_thread_and_reports_its_figures(tmp_path, procs, rig):
    """Wall time: the cycle thread (absolute deadlines) drives the loop; /diagnostics carries the
    figures measured inside the node (period, wall and CPU compute, missed deadlines, GC) and the
    scheduling and memory-locking outcome in words. The e-stop still latches through the thread."""
    from lapcam_msgs.msg import ControllerStatus

    ctl = controller(tmp_path, "-p", "mode:=baseline")
    procs.append(ctl)
    seen = diagnostics(rig)
    rig.wait_connected(ctl)
    rig.wait_status(lambda s: s.mode == 1, 30, "tracking")
    wait_until(rig.node, rig.ex, lambda: any(diag(d).get("loop", "").startswith("own thread, clock_nanosleep")
                                             and diag(d).get("compute_cpu_ms_p99", "nan") != "nan"
                                             for d in seen), 20, "the loop figures on /diagnostics")
    v = next(diag(d) for d in reversed(seen) if diag(d).get("compute_cpu_ms_p99", "nan") != "nan")
    assert v["qp_solver"] == "daqp"
    assert 0.0 < float(v["compute_cpu_ms_p50"]) <= float(v["compute_cpu_ms_p99"])
    assert 0.0 < float(v["compute_ms_p50"]) and float(v["period_ms_p50"]) > 0.0
    assert v["scheduling"].startswith("cycle thread: ") and v["memory"].startswith("memory ")
    assert int(v["missed_deadlines"]) >= 0 and float(v["gc_ms_max"]) >= 0.0
    rig.estop_pub.publish(rig.Bool(data=True))
    rig.wait_status(lambda s: s.mode == ControllerStatus.MODE_ESTOP, 10, "e-stop through the cycle thread")
    wait_until(rig.node, rig.ex, lambda: len(rig.commands) > 20 and not np.any(rig.commands[-20:]), 10,
               "braked to rest: 20 zero commands in a row")


def test_command_watchdog_brakes_when_commands_stop(tmp_path, procs, ros_context):
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from lapcam_nodes.common import RELIABLE_QOS

    wd = NodeProcess.module("lapcam_nodes.command_watchdog",
                            ["-p", "input_topic:=/test/commands", "-p", "output_topic:=/test/arm",
                             "-p", "timeout_s:=0.05", "-p", "decel:=2.0"], dict(os.environ), tmp_path, "watchdog")
    procs.append(wd)
    ctx, ex = ros_context
    node = Node("arm_side", context=ctx)
    ex.add_node(node)
    out: list = []
    node.create_subscription(Float64MultiArray, "/test/arm", lambda m: out.append(np.array(m.data)), RELIABLE_QOS)
    pub = node.create_publisher(Float64MultiArray, "/test/commands", RELIABLE_QOS)
    wait_until(node, ex, lambda: pub.get_subscription_count() > 0 and len(node.get_publishers_info_by_topic("/test/arm")),
               30, "the watchdog")
    cmd = Float64MultiArray(data=[0.3, -0.2, 0.0, 0.1, 0.0, 0.0, 0.0])
    timer = node.create_timer(0.01, lambda: pub.publish(cmd))
    wait_until(node, ex, lambda: len(out) >= 20, 20, "forwarded commands")
    assert np.allclose(out[-1], cmd.data)
    timer.cancel()                              # the controller dies
    k = len(out)
    wait_until(node, ex, lambda: len(out) > k + 3 and not out[-1].any(), 10, "the watchdog to brake to rest")
    tail = np.array(out[k - 1:])
    assert np.abs(np.diff(tail, axis=0)).max() <= 2.0 / 100.0 + 1e-9
    assert "braking to rest" in wd.log()
    node.destroy_node()


def test_sim_watchdog_brakes_the_arm_when_commands_stop(tmp_path, procs, ros_context):
    """What a kill -9 of the controller leaves: no command at all. The sim, standing in for the
    arm's driver, must brake to rest at its watchdog deceleration, not keep the last command."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS, stamp_to_sec

    sim = NodeProcess.module("sim.sim_node", ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
                                              "-p", "width:=160", "-p", "height:=120", "--params-file", "config/sim.yaml",
                                              "-p", "use_wall_time:=true", "-p", "camera_rate:=2.0",
                                              "-p", "publish_truth:=false"], dict(os.environ), tmp_path, "sim")
    procs.append(sim)
    ctx, ex = ros_context
    node = Node("controller_stand_in", context=ctx)
    ex.add_node(node)
    js: list = []
    node.create_subscription(JointState, topics.JOINT_STATES,
                             lambda m: js.append((stamp_to_sec(m.header.stamp), np.array(m.velocity))), SENSOR_QOS)
    pub = node.create_publisher(Float64MultiArray, topics.VELOCITY_COMMAND, RELIABLE_QOS)
    wait_until(node, ex, lambda: pub.get_subscription_count() > 0 and js, 60, f"the sim (log: {sim.log()[-1500:]})")
    cmd = Float64MultiArray(data=[0.15, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    timer = node.create_timer(0.01, lambda: pub.publish(cmd))
    wait_until(node, ex, lambda: np.allclose(js[-1][1], cmd.data, atol=1e-6), 20, "the arm moving")
    timer.cancel()                              # the controller dies: nothing more arrives
    k = len(js)
    wait_until(node, ex, lambda: len(js) > k + 5 and not js[-1][1].any(), 20, "the arm at rest")
    v = np.array([x[1] for x in js[k - 1:]])
    t = np.array([x[0] for x in js[k - 1:]])
    # one message per 10 ms physics step (wall stamps jitter; a dropped message spans two steps)
    n_steps = np.maximum(1, np.round(np.diff(t) / 0.01))
    dv = np.abs(np.diff(v, axis=0)).max(axis=1)
    assert np.all(dv <= n_steps * 2.0 * 0.01 + 1e-9), f"watchdog braking: steps {dv.max():.4f} rad/s"
    assert len(v) >= 4, "braking from 0.15 rad/s at 2 rad/s^2 takes several steps"
    assert "command watchdog: no command" in sim.log()
    node.destroy_node()
