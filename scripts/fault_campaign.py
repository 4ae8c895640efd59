#!/usr/bin/env python3
"""Fault-injection campaign on the simulated stack: figures in benchmarks/faults.txt.

    python scripts/fault_campaign.py            # about 15 min here; --quick for a short run

Part 1, kills: the whole sim stack (lockstep, 320x240, instrument sweep, recorder on). For each
node in turn (camera_stream, tool_tracker, controller, speech_override with a standing voice
stop, lens_cleaning_supervisor in the middle of a cleaning sequence, the sim itself,
bag_recorder) a kill -9 at a random moment, then a restart. Per node: time from the kill
until the arm is at rest (sim time, from /joint_states velocities), the largest RCM error
(/sim/truth), limits violated by the filter's own check (status qp_max_violation) and by an
independent check on the recorded joint states (velocity and acceleration limits of
config/controller.yaml), whether a standing hold survived, and, for the recorder, what the
recovered bag lost of what was published before its last complete chunk.

Part 2, load: the controller alone on wall time against a driver played by this process,
60 s each idle, beside a CPU hog (one core at 100 %), and under a flood of direction messages
on the predictor topic (target 10 000 per second); period p50/p99, compute p99 and missed
deadlines as the node itself measures them (its /diagnostics).

Ground truth (/sim/truth) is used here only to evaluate. Everything runs on a private
ROS_DOMAIN_ID with localhost-only discovery.
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lapcam_nodes.core.params import CONFIG_DIR, config, ros_params
from lapcam_nodes.description import RobotConfig
from lapcam_nodes.launch import REPO, NodeProcess, claim_domain_id, ros_env

OUT = REPO / "benchmarks" / "faults.txt"
ROBOT = ["--params-file", "config/robot.yaml"]
CAMERA = ["--params-file", "config/camera.yaml", "-p", "width:=320", "-p", "height:=240"]
SIMT = ["-p", "use_sim_time:=true"]
LIMITS = {k.split(".", 1)[1]: v for k, v in ros_params(CONFIG_DIR / "controller.yaml").items()
          if k.startswith("limits.")}
QDDOT_MAX = float(LIMITS["qddot_max"])
CONTROLLER = "/ibvs_rcm_controller"
VICTIMS = ["camera_stream", "tool_tracker", "ibvs_rcm_controller", "speech_override",
           "lens_cleaning_supervisor", "bag_recorder", "sim"]


def qdot_limits() -> np.ndarray:
    from lapcam_nodes.core.safety_filter import urdf_joint_limits

    robot = config(RobotConfig, "robot.yaml")
    _, _, vel = urdf_joint_limits(robot.urdf_path, robot.joint_names)
    return float(LIMITS["velocity_scale"]) * vel


# ----------------------------------------------------------------------------- monitor
class Monitor:
    """This process's view of the stack: what it hears, and the commands a person would give."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from lapcam_msgs.msg import CleaningState, ControllerStatus, SimTruth
        from lapcam_nodes import topics
        from lapcam_nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS, stamp_to_sec

        rclpy.init()
        self.node = rclpy.create_node("fault_campaign")
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.t = stamp_to_sec
        self.sim_now = 0.0
        self.gen = 0                         # sim generation: its clock restarts at 0 after a restart
        self.js: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.truth: list[tuple[float, float]] = []
        self.status: list[tuple[float, float, int, str, float]] = []   # (wall, stamp, mode, reason, qp viol)
        self.cleaning: list[tuple[float, int, str]] = []
        self.diag: dict[str, dict[str, str]] = {}
        n = self.node
        n.create_subscription(Clock, "/clock", lambda m: setattr(self, "sim_now", self.t(m.clock)), 10)
        n.create_subscription(JointState, topics.JOINT_STATES, lambda m: self.js.append(
            (self.t(m.header.stamp), np.array(m.position), np.array(m.velocity), self.gen)), SENSOR_QOS)
        n.create_subscription(SimTruth, topics.SIM_TRUTH, lambda m: self.truth.append(
            (self.t(m.header.stamp), m.rcm_error_mm, self.gen)), RELIABLE_QOS)
        n.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, lambda m: self.status.append(
            (time.monotonic(), self.t(m.header.stamp), m.mode, m.reason, m.qp_max_violation, self.gen)), RELIABLE_QOS)
        n.create_subscription(CleaningState, topics.CLEANING_STATE, lambda m: self.cleaning.append(
            (time.monotonic(), m.state, m.reason)), LATCHED_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.say_pub = n.create_publisher(String, topics.VOICE_TEXT, RELIABLE_QOS)
        self.clean_pub = n.create_publisher(String, topics.CLEANING_REQUEST, RELIABLE_QOS)
        self.ack = n.create_client(Trigger, topics.CLEANING_ACK)
        self.String, self.Trigger = String, Trigger

    def _on_diag(self, msg):
        for st in msg.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)

    def wait(self, pred, timeout: float, what: str) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.ex.spin_once(timeout_sec=0.02)
        print(f"  [campaign] timed out after {timeout:.0f} s waiting for {what}", flush=True)
        return False

    def last_status(self):
        return self.status[-1] if self.status else None

    def tracking(self, since: float = -1.0) -> bool:
        """The last status says tracking, and it arrived after ``since`` (wall, monotonic)."""
        s = self.last_status()
        return s is not None and s[2] == 1 and s[0] > since

    def say(self, text: str, until, timeout: float = 30.0) -> bool:
        """Say it (again every 2 s: the controller may match a restarted node late) until ``until()``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.say_pub.publish(self.String(data=text))
            if self.wait(until, 2.0, f"the effect of {text!r}"):
                return True
        return False

    def close(self):
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown()


# ----------------------------------------------------------------------------- the stack
class Stack:
    def __init__(self, env: dict, logs: Path, bag_root: Path):
        self.env, self.logs, self.bag_root = env, logs, bag_root
        self.procs: dict[str, NodeProcess] = {}
        self.bags: list[Path] = []
        self.restarts = 0

    def args(self, name: str, q0: list[float] | None = None) -> tuple[str, list[str]]:
        if name == "camera_stream":
            return "lapcam_nodes.camera_stream", CAMERA + SIMT + ["-p", "source:=topic"]
        if name == "tool_tracker":
            return "lapcam_nodes.tool_tracker_node", SIMT
        if name == "speech_override":
            return "lapcam_nodes.speech_override", ["--params-file", "config/speech.yaml"]
        if name == "lens_cleaning_supervisor":
            return "lapcam_nodes.lens_cleaning_supervisor", ROBOT + ["--params-file", "config/supervisor.yaml"] + SIMT
        if name == "ibvs_rcm_controller":
            return "lapcam_nodes.ibvs_rcm_controller", ROBOT + CAMERA + ["--params-file", "config/controller.yaml"] + SIMT
        if name == "bag_recorder":
            bag = self.bag_root / f"run_{len(self.bags)}"
            self.bags.append(bag)
            return "lapcam_nodes.bag_recorder", SIMT + [
                "-p", f"output:={bag}", "-p", "topics:=['all']",
                "-p", "exclude:=['/rosout', '/parameter_events', '/sim/camera/image_raw', '/sim/camera/camera_info']"]
        if name == "sim":
            extra = ["-p", f"initial_joint_positions:={[float(x) for x in q0]}"] if q0 is not None else []
            waits = "['camera_stream', 'tool_tracker', 'ibvs_rcm_controller', 'lens_cleaning_supervisor', 'bag_recorder']"
            return "sim.sim_node", ROBOT + CAMERA + ["--params-file", "config/sim.yaml", "-p", "scenario:=sweep",
                                                     "-p", "seed:=3", "-p", "duration:=0.0",
                                                     "-p", f"wait_for_nodes:={waits}"] + extra
        raise KeyError(name)

    def start(self, name: str, q0=None) -> None:
        module, args = self.args(name, q0)
        tag = f"{name}_{self.restarts}"
        self.procs[name] = NodeProcess.module(module, args, self.env, self.logs, tag)

    def restart(self, name: str, q0=None) -> None:
        self.procs[name].stop(timeout=2.0)
        self.restarts += 1
        self.start(name, q0)

    def stop(self) -> None:
        for name in ["sim"] + [n for n in self.procs if n != "sim"]:
            if name in self.procs:
                self.procs[name].stop()


@dataclass
class FaultResult:
    node: str
    kill_t: float
    rest_ms: str = ""
    speed_at_kill: float = float("nan")   # max |qdot_j| (rad/s) of the last joint state before the kill
    rcm_max_mm: float = float("nan")
    filter_max_violation: float = float("nan")
    velocity_violations: int = 0
    accel_violations: int = 0
    accel_max: float = 0.0
    hold_kept: str = "n/a"
    bag_lost: str = "n/a"
    notes: list[str] = field(default_factory=list)


def _window(rows, t0, t1, gen):
    return [r for r in rows if t0 <= r[0] <= t1 and r[-1] == gen]


def evaluate(mon: Monitor, res: FaultResult, t0: float, t1: float, qdot_max: np.ndarray,
             expect_rest: bool) -> None:
    js = sorted(_window(mon.js, t0, t1, mon.gen), key=lambda r: r[0])
    before = [r for r in js if r[0] <= res.kill_t]
    if before:
        res.speed_at_kill = float(np.abs(before[-1][2]).max())
    if expect_rest:
        after = [r for r in js if r[0] >= res.kill_t]
        rest = next((i for i in range(len(after))
                     if all(np.abs(r[2]).max() < 1e-9 for r in after[i:i + 5]) and len(after[i:i + 5]) == 5), None)
        res.rest_ms = f"{1e3 * (after[rest][0] - res.kill_t):.0f}" if rest is not None else "not at rest"
    tr = _window(mon.truth, t0, t1, mon.gen)
    res.rcm_max_mm = max((r[1] for r in tr), default=float("nan"))
    st = [s for s in mon.status if t0 <= s[1] <= t1 and s[-1] == mon.gen]
    res.filter_max_violation = max((s[4] for s in st), default=float("nan"))
    for (ta, _, va, _), (tb, _, vb, _) in zip(js, js[1:]):
        if np.any(np.abs(vb) > qdot_max * (1 + 1e-6) + 1e-9):
            res.velocity_violations += 1
        h = tb - ta
        if not 0.0 < h <= 0.05:          # a gap, or the sim restarted (its clock went back)
            continue
        acc = float(np.abs(vb - va).max() / h)
        res.accel_max = max(res.accel_max, acc)
        if acc > QDDOT_MAX * (1 + 1e-6) + 1e-9:
            res.accel_violations += 1


def count_status_in_bag(bag: Path) -> set[float]:
    from lapcam_nodes.bag import BagReader

    stamps = set()
    with BagReader(bag) as r:
        for _, _, _, msg in r.decoded(["/lapcam/controller/status"]):
            stamps.add(round(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, 6))
    return stamps


def bag_loss(mon: Monitor, bag: Path, wall_from: float, wall_to: float, flush_s: float = 2.0) -> str:
    """Statuses the campaign heard between ``wall_from`` and ``wall_to`` that ``bag`` lacks: those
    heard more than ``flush_s`` (the recorder's flush period, twice) before ``wall_to`` must be in
    complete chunks; the rest may have been in the open chunk a kill cut off."""
    stamps = count_status_in_bag(bag)
    heard = [s for s in mon.status if wall_from <= s[0] <= wall_to]
    old = {round(s[1], 6) for s in heard if s[0] <= wall_to - flush_s}
    tail = {round(s[1], 6) for s in heard if s[0] > wall_to - flush_s}
    return (f"{len(old - stamps)} of {len(old)} lost; of the last {flush_s:.0f} s "
            f"{len(tail - stamps)} of {len(tail)} not in a complete chunk")


def run_kills(args, env, workdir: Path) -> tuple[list[FaultResult], dict]:
    logs = workdir / "logs"
    logs.mkdir()
    rng = random.Random(args.seed)
    qdot_max = qdot_limits()
    mon = Monitor()
    stack = Stack(env, logs, workdir / "bags")
    results: list[FaultResult] = []
    t_start = time.monotonic()
    try:
        for name in ["camera_stream", "tool_tracker", "speech_override", "lens_cleaning_supervisor",
                     "ibvs_rcm_controller", "bag_recorder"]:
            stack.start(name)
        stack.start("sim")
        recorder_started = time.monotonic()
        if not mon.wait(mon.tracking, 180, "the stack to track the tool"):
            raise RuntimeError("the stack never tracked: see " + str(logs))
        mon.spin(args.warmup)
        t_prev_end = 0.0
        for k, name in enumerate(VICTIMS):
            print(f"[campaign] {k + 1}/{len(VICTIMS)} kill -9 {name} "
                  f"(sim t = {mon.sim_now:.1f} s, {time.monotonic() - t_start:.0f} s wall)", flush=True)
            mon.wait(mon.tracking, 30, "tracking before the kill")
            if name == "speech_override":
                mon.say("stop", lambda: (s := mon.last_status()) is not None and s[3].startswith("voice stop"))
            if name == "lens_cleaning_supervisor":
                mon.clean_pub.publish(mon.String(data="campaign: clean"))
                mon.wait(lambda: (s := mon.last_status()) is not None and s[2] == 3, 30, "the cleaning sequence")
            mon.spin(rng.uniform(0.3, 1.5))           # a random moment
            q_last = mon.js[-1][1].tolist() if mon.js else None
            res = FaultResult(name, mon.sim_now)
            wall_kill = time.monotonic()
            stack.procs[name].kill(signal.SIGKILL)
            t0 = max(res.kill_t - 1.0, t_prev_end)
            expect_rest = name in ("camera_stream", "tool_tracker", "ibvs_rcm_controller")
            if expect_rest:
                mon.wait(lambda: len(mon.js) > 6 and all(r[0] > res.kill_t and not np.abs(r[2]).any()
                                                         for r in mon.js[-6:]), 90, "the arm at rest")
            else:
                mon.spin(2.0)
            if name == "sim":
                mon.gen += 1
                stack.restart("sim", q_last)
                res.notes.append("the sim is the arm: after its restart the clock starts again at 0 "
                                 "(the controller resynchronises: 'clock went back')")
            elif name == "bag_recorder":
                broken, first_started = stack.bags[-1], recorder_started
                stack.restart(name)
                recorder_started = time.monotonic()
                from lapcam_nodes.bag import recover
                rep = recover(broken, workdir / "recovered")
                res.bag_lost = bag_loss(mon, workdir / "recovered", first_started + 5.0, wall_kill)
                res.notes.append(rep.summary())
            else:
                stack.restart(name)
            if name == "speech_override":
                kept = mon.wait(lambda: mon.diag.get("/speech_override", {}).get("hold") == "stop", 60,
                                "the new speech_override to recover the stop")
                mon.spin(2.0)
                held = [s for s in mon.status if s[0] >= wall_kill]
                ok = kept and all(s[3].startswith("voice stop") for s in held)
                res.hold_kept = "yes" if ok else f"NO ({sorted({s[3] for s in held})[:3]})"
                mon.say("resume", lambda: (s := mon.last_status()) is not None and not s[3].startswith("voice stop"),
                        60)
            elif name == "lens_cleaning_supervisor":
                n0 = len(mon.cleaning)
                mon.wait(lambda: len(mon.cleaning) > n0, 60, "the new supervisor's state")
                mon.spin(2.0)
                held = [s for s in mon.status if s[0] >= wall_kill]
                ok = all(s[2] != 1 for s in held) and all(c[1] == 6 for c in mon.cleaning[n0:])
                res.hold_kept = "yes" if ok else "NO"
                res.notes.append(f"new supervisor: {mon.cleaning[-1][2] if len(mon.cleaning) > n0 else 'silent'}")
                if mon.ack.wait_for_service(timeout_sec=20):
                    fut = mon.ack.call_async(mon.Trigger.Request())
                    mon.wait(fut.done, 10, "acknowledge")
            restarted = time.monotonic()
            if not mon.wait(lambda: mon.tracking(restarted), 60, f"tracking after restarting {name}"):
                s = mon.last_status()
                res.notes.append(f"not tracking 60 s after the restart ({s[3] if s else 'no status'})")
            if name == "sim":
                # the restarted sim's clock runs from 0: evaluate on its new timeline separately
                evaluate(mon, res, 0.0, mon.sim_now, qdot_max, False)
                res.rest_ms = "n/a (the arm itself)"
            else:
                evaluate(mon, res, t0, mon.sim_now, qdot_max, expect_rest)
            if name == "bag_recorder":
                res.rest_ms = "n/a (keeps tracking)"
            elif name in ("speech_override", "lens_cleaning_supervisor"):
                res.rest_ms = "held before the kill"
            t_prev_end = mon.sim_now
            results.append(res)
            print(f"  -> rest {res.rest_ms} ms, RCM max {res.rcm_max_mm:.3f} mm, accel max {res.accel_max:.3f}, "
                  f"hold kept {res.hold_kept}, bag {res.bag_lost}", flush=True)
        mon.spin(4.0)
        t_end = time.monotonic()
    finally:
        stack.stop()
    final = stack.bags[-1]
    summary = {"wall_s": time.monotonic() - t_start, "logs": str(logs),
               "final_bag": bag_loss(mon, final, recorder_started + 5.0, t_end, 0.0) if final.exists() else "missing"}
    mon.close()
    return results, summary


# ----------------------------------------------------------------------------- load runs
def flood_publisher(rate: float, seconds: float) -> None:
    """A separate process: DirectionCommand on the predictor topic at ``rate`` per second."""
    import rclpy

    from lapcam_msgs.msg import DirectionCommand
    from lapcam_nodes import topics
    from lapcam_nodes.common import RELIABLE_QOS

    rclpy.init()
    node = rclpy.create_node("flood")
    pub = node.create_publisher(DirectionCommand, topics.DIRECTION, RELIABLE_QOS)
    msg = DirectionCommand(du=1, source="voice", ttl=0.5)
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < seconds:
        target = int((time.monotonic() - t0) * rate)
        while n < target:
            pub.publish(msg)
            n += 1
        time.sleep(0.001)
    print(f"FLOOD {n} {time.monotonic() - t0:.3f}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def run_load(args, env, workdir: Path) -> list[dict]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, JointState

    from lapcam_msgs.msg import ToolObservation
    from lapcam_nodes import topics
    from lapcam_nodes.common import SENSOR_QOS

    robot = config(RobotConfig, "robot.yaml")
    rows = []
    for case in ("idle", "cpu hog", "flood"):
        print(f"[campaign] load: {case} for {args.load_s:.0f} s", flush=True)
        logs = workdir / f"load_{case.replace(' ', '_')}"
        logs.mkdir()
        ctl = NodeProcess.module("lapcam_nodes.ibvs_rcm_controller",
                                 ROBOT + ["--params-file", "config/camera.yaml", "--params-file", "config/controller.yaml",
                                          "-p", "mode:=baseline"], env, logs, "controller")
        rclpy.init()
        node = rclpy.create_node("driver")
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        js_pub = node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        info_pub = node.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
        tool_pub = node.create_publisher(ToolObservation, topics.TOOL_TIP, SENSOR_QOS)
        diag = {}
        from diagnostic_msgs.msg import DiagnosticArray
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.update(
            {st.name: {kv.key: kv.value for kv in st.values} for st in m.status}), 50)
        t0 = time.monotonic()

        def tick():
            stamp = node.get_clock().now().to_msg()
            js = JointState(name=list(robot.joint_names), position=list(robot.initial_joint_positions))
            js.header.stamp = stamp
            js_pub.publish(js)
            info = CameraInfo(width=640, height=480)
            info.header.stamp = stamp
            info_pub.publish(info)
            ph = time.monotonic() - t0
            tool = ToolObservation(visible=True, u=320 + 150 * np.sin(ph), v=240 + 100 * np.cos(0.7 * ph),
                                   confidence=0.9, depth=float("nan"))
            tool.header.stamp = stamp
            tool_pub.publish(tool)

        node.create_timer(0.01, tick)
        end = time.monotonic() + 60
        while time.monotonic() < end and CONTROLLER not in diag:
            ex.spin_once(timeout_sec=0.02)
        end = time.monotonic() + 5.0                      # settle, then measure over a fresh minute window
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        before = dict(diag.get(CONTROLLER, {}))
        extra = None
        if case == "cpu hog":
            extra = subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
        elif case == "flood":
            extra = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--flood-publisher",
                                      str(args.flood_rate), str(args.load_s)], env=env, cwd=REPO,
                                     stdout=subprocess.PIPE, text=True, start_new_session=True)
        end = time.monotonic() + args.load_s
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        after = dict(diag.get(CONTROLLER, {}))
        flood = ""
        if extra is not None:
            if case == "flood":
                out, _ = extra.communicate(timeout=30)
                parts = [ln.split() for ln in out.splitlines() if ln.startswith("FLOOD")]
                if parts:
                    flood = f"{int(parts[-1][1]) / float(parts[-1][2]):.0f}/s sent"
            else:
                os.killpg(extra.pid, signal.SIGKILL)
                extra.wait()
        node.destroy_node()
        rclpy.shutdown()
        ctl.stop()
        missed = int(after.get("missed_deadlines", 0)) - int(before.get("missed_deadlines", 0))
        dropped = int(after.get("dropped_predictor", 0)) - int(before.get("dropped_predictor", 0))
        rows.append(dict(case=case, period_p50=after.get("period_ms_p50", "?"), period_p99=after.get("period_ms_p99", "?"),
                         compute_p99=after.get("compute_ms_p99", "?"), rate=after.get("rate_hz", "?"),
                         missed=missed, dropped=dropped, flood=flood, errors=after.get("cycle_errors", "?")))
        print(f"  -> {rows[-1]}", flush=True)
    return rows


KILLS, LOAD = "## kill -9 and restart", "## controller under load"


def previous_section(path: Path, heading: str) -> list[str]:
    """A part not run this time keeps its lines (and its own date line) from the last file."""
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.startswith(heading)), None)
    if start is None:
        return []
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start:end]


def write(results, summary, load_rows, args) -> str:
    stamp = (f"# {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, "
             f"load average before {args.load_before}; seed {args.seed}")
    lines = ["# Fault-injection campaign: python scripts/fault_campaign.py [--skip-kills | --skip-load]"]
    if args.skip_kills:
        lines += [""] + previous_section(args.out, KILLS)
    else:
        lines += ["", *kills_section(results, summary, stamp)]
    if args.skip_load:
        lines += previous_section(args.out, LOAD)
    else:
        lines += load_section(load_rows, args, stamp)
    lines += ["# mutated bags: scripts/fuzz_bags.py, figures in benchmarks/bag_fuzz.txt"]
    return "\n".join(lines) + "\n"


def kills_section(results, summary, stamp) -> list[str]:
    lines = [f"{KILLS}, one node at a time (sim stack, lockstep sim time, 320x240, sweep)", stamp,
             f"# rest: sim time from the kill until /joint_states velocities are zero; RCM: /sim/truth over the"
             f" window; filter: max qp_max_violation in the status; independent: /joint_states against"
             f" |qdot| <= velocity limits and |dqdot/dt| <= {QDDOT_MAX} rad/s^2. Braking at that limit"
             f" takes |qdot| / {QDDOT_MAX} s after the watchdog or staleness timeout, so the rest time of a"
             f" kill at speed v is the timeout + v / {QDDOT_MAX} (|qdot| max: rad/s at the kill)", "",
             f"{'node':<26}{'kill t (s)':>11}{'|qdot| max':>11}{'rest (ms)':>24}{'RCM max (mm)':>14}{'filter viol':>13}"
             f"{'vel viol':>10}{'acc viol':>10}{'acc max':>9}  {'hold kept':<10} bag lost"]
    for r in results:
        lines.append(f"{r.node:<26}{r.kill_t:>11.2f}{r.speed_at_kill:>11.3f}{r.rest_ms:>24}{r.rcm_max_mm:>14.3f}"
                     f"{r.filter_max_violation:>13.2e}{r.velocity_violations:>10d}{r.accel_violations:>10d}"
                     f"{r.accel_max:>9.3f}  {r.hold_kept:<10} {r.bag_lost}")
    lines.append("")
    for r in results:
        for n in r.notes:
            lines.append(f"# {r.node}: {n}")
    lines += [f"# final bag (recorder restarted after its kill) against what the campaign heard: {summary['final_bag']}",
              f"# wall time {summary['wall_s']:.0f} s", ""]
    return lines


def load_section(load_rows, args, stamp) -> list[str]:
    lines = [f"{LOAD} ({args.load_s:.0f} s each; figures from the node's own /diagnostics)", stamp, "",
              f"{'case':<10}{'period p50 (ms)':>16}{'period p99 (ms)':>16}{'compute p99 (ms)':>17}{'rate (Hz)':>10}"
              f"{'missed (>15 ms)':>16}{'dropped':>9}  flood"]
    for row in load_rows:
        lines.append(f"{row['case']:<10}{row['period_p50']:>16}{row['period_p99']:>16}{row['compute_p99']:>17}"
                     f"{row['rate']:>10}{row['missed']:>16}{row['dropped']:>9}  {row['flood']}")
    return lines + [""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short load runs (15 s) and warm-up")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--skip-kills", action="store_true")
    ap.add_argument("--skip-load", action="store_true")
    ap.add_argument("--flood-rate", type=float, default=10000.0)
    ap.add_argument("--flood-publisher", nargs=2, metavar=("RATE", "SECONDS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.flood_publisher:
        flood_publisher(float(args.flood_publisher[0]), float(args.flood_publisher[1]))
        return 0
    args.load_s = 15.0 if args.quick else 60.0
    args.warmup = 2.0 if args.quick else 5.0
    args.load_before = " ".join(f"{x:.1f}" for x in os.getloadavg())
    env = ros_env(claim_domain_id())
    os.environ.update(env)
    workdir = Path(tempfile.mkdtemp(prefix="lapcam-faults-"))
    print(f"[campaign] ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, work dir {workdir}", flush=True)
    results, summary = ([], {"wall_s": 0.0, "final_bag": "not run"}) if args.skip_kills else run_kills(args, env, workdir)
    load_rows = [] if args.skip_load else run_load(args, env, workdir)
    text = write(results, summary, load_rows, args)
    args.out.write_text(text)
    print(text)
    shutil.rmtree(workdir / "bags", ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
