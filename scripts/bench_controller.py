#!/usr/bin/env python3
"""Benchmark of the 100 Hz controller cycle (ControllerCore: inputs, kinematics, law, QP filter), before and after.

Every configuration runs in its own child process (same machine, same run): the code of a
git ref ("before", `--before`, default the commit before issue 14's cycle work) against this
tree with either QP backend ("after": daqp or osqp). Both sides build the core the way the
node does (controller_from_params from config/), with the same real-time settings (GC frozen
and disabled, collection after the cycle; memory locked and SCHED_FIFO when granted). Each
child runs the real loop: every period (absolute deadlines, clock_nanosleep TIMER_ABSTIME) a
kinematic arm moves by the last command, a moving 3D target is projected into the image,
and the core gets the joint state, the CameraInfo and the tool tip, then steps. The paced
runs time the whole cycle (inputs + step) in CPU time of the thread (time.thread_time_ns:
robust to the other jobs on a shared machine) and wall time; the loop period error
|period - dt| comes from the wake-up times. Each configuration runs idle and again with two
CPU-bound processes beside it (--hogs 2). A back-to-back run times the stages (kinematics,
law, filter) with wrappers around the core's own objects. A DDS part (--dds S) runs the
controller node itself (wall time) against a 100 Hz fake rig and reads the figures the node
reports on /diagnostics. A reference run paces a fixed synthetic workload (no controller) the same
three ways (slept, polled, back to back): the factor by which the same work slows down after a
sleep on this machine, beside the controller's own. The idle loop of this tree runs --repeats
times as configured (loop.wake_early_s of config/controller.yaml) and as often with the early
wake off, interleaved, with the loop thread's CPU share beside each.

    python scripts/bench_controller.py                    # writes benchmarks/controller.txt
    python scripts/bench_controller.py --seconds 5 --no-write --no-dds
"""
from __future__ import annotations

import argparse
import datetime as _dt
import inspect
import json
import math
import multiprocessing as mp
import os
import platform
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BEFORE_REF = "31c11af"   # main before issue 14's cycle work (the same core API, the same config)
PACED = ("total",)
HOT = ("jac", "law", "qp", "total")
STAGE_NAMES = {"jac": "Jacobians (kin.update)", "law": "IBVS-RCM law", "qp": "QP filter (incl. its check)",
               "total": "whole cycle (inputs + step)"}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _pct(a, ps=(50, 99)):
    a = np.asarray(a, dtype=float)
    return [float(np.percentile(a, p)) for p in ps] + [float(a.max())]


def _poll_until(t_ns: int, _now=time.monotonic_ns) -> None:
    """Wait for t_ns (CLOCK_MONOTONIC) by polling the clock: the core never idles."""
    while _now() < t_ns:
        pass


def run(seconds: float, rate: float, seed: int = 0, paced: bool = True, backend: str | None = None,
        realtime: int = 0, spin: bool = False, wake_early: float | None = None) -> dict:
    """The loop in this process (the child); imports whatever lapcam_nodes PYTHONPATH finds first.
    paced=False runs the same cycles back to back (no sleep) and times the stages; spin=True
    waits for each deadline by polling the clock instead of sleeping (the core never idles).
    wake_early: the sleep's early wake in s (None: loop.wake_early_s of config/, as the node;
    code without the setting sleeps to the deadline)."""
    from lapcam_nodes.core.camera import CameraModel
    from lapcam_nodes.core.controller import MODE_TRACKING, controller_from_params
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.core.params import ros_params
    from lapcam_nodes.core.realtime import GcGuard, lock_memory, make_sleep_until

    notes = []
    robot = ros_params(ROOT / "config" / "robot.yaml")
    robot["urdf_path"] = str(ROOT / robot["urdf_path"])
    flat = ros_params(ROOT / "config" / "controller.yaml")
    if backend:
        flat["limits.qp_solver"] = backend
    cam = CameraModel.from_params(ros_params(ROOT / "config" / "camera.yaml"))
    core = controller_from_params(flat, robot, cam)
    names = list(robot["joint_names"])
    K_flat = cam.K.ravel()
    plant = ScopeKinematics(robot["urdf_path"], names)          # the simulated arm (not timed)
    dt = 1.0 / rate
    rng = np.random.default_rng(seed)
    cpu_clock, clock = time.thread_time_ns, time.perf_counter_ns
    stage = {k: 0 for k in HOT}
    if not paced:   # stage timers around the core's own objects (their overhead is in these figures)
        def timed(obj, name, key):
            fn = getattr(obj, name)

            def wrapper(*a, **kw):
                t0 = cpu_clock()
                r = fn(*a, **kw)
                stage[key] += cpu_clock() - t0
                return r
            setattr(obj, name, wrapper)
        timed(core.kin, "update", "jac")
        timed(core.law, "compute", "law")
        timed(core.filter, "filter", "qp")

    q = np.array(robot["initial_joint_positions"], dtype=float)
    plant.update(q)
    # Target: a point 80 mm in front of the lens circling at 0.5 rad/s (15 mm radius),
    # jumping by up to 15 mm every 4 s so that the limits bind now and then (and the tip stays
    # in view: a tip that leaves it makes the baseline hold, which is not the cycle to time).
    R0, c0 = plant.T_cam[:3, :3].copy(), plant.T_cam[:3, 3].copy()
    centre = c0 + R0 @ np.array([0.0, 0.0, 0.08])
    offset = np.zeros(3)
    core.warm_up(q)

    steps = int(round(seconds * rate))
    t_wake = np.zeros(steps, dtype=np.int64)
    wall = {k: np.zeros(steps) for k in HOT}
    cpu = {k: np.zeros(steps) for k in HOT}
    px_err, rcm_err = np.zeros(steps), np.zeros(steps)
    qp_ok, tracking, qp_viol = np.zeros(steps, dtype=bool), np.zeros(steps, dtype=bool), np.zeros(steps)
    if wake_early is None:
        wake_early = float(flat.get("loop.wake_early_s", 0.0))
    if spin:
        sleep_until, sleep_how = _poll_until, "busy-wait on CLOCK_MONOTONIC"
    elif inspect.signature(make_sleep_until).parameters:
        sleep_until, sleep_how = make_sleep_until(wake_early)
    else:
        sleep_until, sleep_how = make_sleep_until()
    period_ns = int(round(1e9 / rate))
    overruns = 0
    if realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
            notes.append(f"SCHED_FIFO {realtime}")
        except OSError as e:
            notes.append(f"SCHED_FIFO {realtime} NOT granted ({e})")
    notes.append(lock_memory())
    guard = GcGuard(dt, 1.0, 60.0)
    guard.start()
    ru0 = resource.getrusage(resource.RUSAGE_THREAD)
    loop_cpu0, loop_wall0 = cpu_clock(), clock()
    deadline = time.monotonic_ns() + period_ns
    for k in range(steps):
        if paced:
            sleep_until(deadline)
        t_wake[k] = time.monotonic_ns()
        t = k * dt
        if k % int(4 * rate) == 0 and k > 0:
            offset = R0 @ np.r_[rng.uniform(-0.015, 0.015, 2), 0.0]
        P = centre + offset + R0 @ (0.015 * np.array([math.cos(0.5 * t), math.sin(0.5 * t), 0.0]))
        plant.update(q)
        Pc = plant.T_cam[:3, :3].T @ (P - plant.T_cam[:3, 3])
        u, v = (float(x) for x in cam.project(Pc))
        visible = 0.0 <= u <= cam.width and 0.0 <= v <= cam.height
        for key in stage:
            stage[key] = 0
        w0, u0 = clock(), cpu_clock()
        core.set_joint_state(t, names, q)                  # the inputs, as the node's callbacks do
        core.set_camera_info(t, K_flat, cam.width, cam.height)
        core.set_tool(t, visible, u, v, 0.9, float(Pc[2]))
        out = core.step(t)
        w1, u1 = clock(), cpu_clock()
        guard.after_cycle()                                   # after the cycle's output: not timed
        wall["total"][k], cpu["total"][k] = (w1 - w0) * 1e-6, (u1 - u0) * 1e-6
        for key in ("jac", "law", "qp"):
            cpu[key][k] = wall[key][k] = stage[key] * 1e-6
        q = q + dt * out.qdot                                  # kinematic simulation
        px_err[k] = math.hypot(u - core.principal_point[0], v - core.principal_point[1])
        rcm_err[k] = out.rcm_error_mm
        qp_ok[k], tracking[k], qp_viol[k] = out.qp_ok, out.mode == MODE_TRACKING, out.qp_max_violation
        deadline += period_ns
        now = time.monotonic_ns()
        if paced and now > deadline:  # overran a whole period: count it and resynchronise
            overruns += 1
            deadline = now + period_ns
    ru1 = resource.getrusage(resource.RUSAGE_THREAD)
    loop_share = (cpu_clock() - loop_cpu0) / max(clock() - loop_wall0, 1)   # of one core, waits included
    guard.stop()
    notes.append(f"GC collections after cycles: max {guard.max_ms:.3f} ms")
    period_ms = np.diff(t_wake) * 1e-6
    return dict(
        steps=steps, dt_ms=dt * 1e3, sleep_how=sleep_how, overruns=overruns, notes=notes, loop_share=loop_share,
        period=_pct(period_ms), period_err=_pct(np.abs(period_ms - dt * 1e3)),
        wall={k: _pct(v) for k, v in wall.items()}, cpu={k: _pct(v) for k, v in cpu.items()},
        invol_cs=ru1.ru_nivcsw - ru0.ru_nivcsw, qp_ok=int(qp_ok.sum()), tracking=int(tracking.sum()),
        qp_viol_max=float(qp_viol.max()), rcm_max_mm=float(np.nanmax(rcm_err)),
        px_p50=float(np.percentile(px_err, 50)), q_final=q.tolist(),
    )


def run_fixed(seconds: float, rate: float, pacing: str, realtime: int = 0) -> dict:
    """A fixed synthetic workload (small numpy products and Python scalar arithmetic, no
    controller) paced like the cycle: "slept" (clock_nanosleep to each deadline), "polled"
    (the clock polled) or "b2b" (back to back). The same work under each pacing: how much of
    the slept loop's cost is the machine's (a halted vCPU resumes slower) rather than the code's."""
    from lapcam_nodes.core.realtime import GcGuard, lock_memory, make_sleep_until

    rng = np.random.default_rng(0)
    A, b = rng.random((8, 8)), rng.random(8)

    def work() -> float:
        acc = 0.0
        for i in range(120):
            x = A.dot(b)
            acc += float(x[0]) + math.sqrt(abs(acc) + 1.0)
            d = {"k": i, "v": acc}
            acc += d["k"] * 1e-9
        return acc

    sleep_until = _poll_until if pacing == "polled" else make_sleep_until()[0]
    if realtime and pacing != "polled":
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
        except OSError:
            pass
    lock_memory()
    guard = GcGuard(1.0 / rate, 1.0, 60.0)
    guard.start()
    period_ns = int(round(1e9 / rate))
    steps = int(round(seconds * rate))
    cpu = np.zeros(steps)
    deadline = time.monotonic_ns() + period_ns
    for k in range(steps):
        if pacing != "b2b":
            sleep_until(deadline)
        c0 = time.thread_time_ns()
        work()
        cpu[k] = (time.thread_time_ns() - c0) * 1e-6
        guard.after_cycle()
        deadline += period_ns
    guard.stop()
    return {"cpu": _pct(cpu[min(20, steps - 1):])}


# ------------------------------------------------------------------ parent
def _hog() -> None:
    while True:
        pass


class Hogs:
    """n CPU-bound processes beside the benchmark (stopped by their own pid)."""

    def __init__(self, n: int):
        self.procs = [mp.get_context("fork").Process(target=_hog, daemon=True) for _ in range(n)]

    def __enter__(self):
        for p in self.procs:
            p.start()
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.terminate()
            p.join(2.0)


def _before_tree(ref: str) -> Path:
    """The code of `ref` (lapcam_nodes, sim) in a temporary folder, for the 'before' children."""
    d = Path(tempfile.mkdtemp(prefix="bench_before_"))
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "lapcam_nodes", "sim"],
                          check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(d)], input=arch, check=True)
    return d


def _child(code: Path, args: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args],
                         env=env, capture_output=True, text=True, cwd=str(ROOT))
    if out.returncode != 0:
        raise RuntimeError(f"child {args} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class FakeRig:
    """Arm driver + camera + tracker at 100 Hz as the controller sees them: joint states that
    follow the velocity commands, CameraInfo with the configured K, a tool tip circling near
    the principal point; it records the ControllerStatus messages."""

    def __init__(self, ctx, executor):
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo, JointState
        from std_msgs.msg import Float64MultiArray

        from lapcam_msgs.msg import ControllerStatus, ToolObservation
        from lapcam_nodes import topics
        from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS
        from lapcam_nodes.core.camera import CameraModel
        from lapcam_nodes.core.params import ros_params

        robot = ros_params(ROOT / "config" / "robot.yaml")
        self.cam = CameraModel.from_params(ros_params(ROOT / "config" / "camera.yaml"))
        self.names = list(robot["joint_names"])
        self.q = np.array(robot["initial_joint_positions"], dtype=float)
        self.qdot = np.zeros(len(self.q))
        self.node = Node("bench_fake_rig", context=ctx)
        executor.add_node(self.node)
        self.JointState, self.CameraInfo, self.ToolObservation = JointState, CameraInfo, ToolObservation
        self.js_pub = self.node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        self.info_pub = self.node.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
        self.tool_pub = self.node.create_publisher(ToolObservation, topics.TOOL_TIP, SENSOR_QOS)
        self.status: list = []
        self.node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, self.status.append, RELIABLE_QOS)
        self.node.create_subscription(Float64MultiArray, topics.VELOCITY_COMMAND, self._on_command, RELIABLE_QOS)
        self.t0 = time.monotonic()
        self.node.create_timer(0.01, self._tick)

    def _on_command(self, msg) -> None:
        if len(msg.data) == len(self.q):
            self.qdot = np.array(msg.data)

    def _tick(self) -> None:
        self.q = self.q + 0.01 * self.qdot
        stamp = self.node.get_clock().now().to_msg()
        js = self.JointState(name=self.names, position=self.q.tolist(), velocity=self.qdot.tolist())
        js.header.stamp = stamp
        self.js_pub.publish(js)
        info = self.CameraInfo(width=self.cam.width, height=self.cam.height, k=self.cam.K.ravel().tolist())
        info.header.stamp = stamp
        self.info_pub.publish(info)
        a = time.monotonic() - self.t0
        tool = self.ToolObservation(visible=True, u=float(self.cam.cx + 60.0 * math.cos(0.5 * a)),
                                    v=float(self.cam.cy + 40.0 * math.sin(0.5 * a)), confidence=0.9,
                                    depth=float("nan"))
        tool.header.stamp = stamp
        self.tool_pub.publish(tool)


def dds_run(code: Path, seconds: float, realtime: int) -> dict:
    """The controller node itself (wall time) in its own process, code from `code` (PYTHONPATH;
    `python -P` keeps this tree from shadowing it), against the 100 Hz FakeRig; the figures
    are the ones the node reports on /diagnostics at the end (its own last-minute window)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from lapcam_nodes.common import diagnostic_values
    from lapcam_nodes.launch import NodeProcess, claim_domain_id, ros_env

    env = ros_env(claim_domain_id())
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                             "FASTRTPS_DEFAULT_PROFILES_FILE")})
    env["PYTHONPATH"] = f"{code}{os.pathsep}{env.get('PYTHONPATH', '')}"
    logs = Path(tempfile.mkdtemp(prefix="bench_dds_"))
    node = NodeProcess([sys.executable, "-P", "-c", "from lapcam_nodes.ibvs_rcm_controller import main; main()",
                        "--ros-args", "--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
                        "--params-file", "config/controller.yaml", "-p", "mode:=baseline",
                        "-p", "joint_state_timeout:=0.5", "-p", f"realtime_priority:={realtime}"],
                       env, logs, "controller")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    rig = FakeRig(ctx, ex)
    seen: list = []
    rig.node.create_subscription(DiagnosticArray, "/diagnostics", seen.append, 50)
    try:
        t_end = time.monotonic() + 60.0
        while time.monotonic() < t_end and not any(s.mode == 1 for s in rig.status):
            ex.spin_once(timeout_sec=0.05)
        if not any(s.mode == 1 for s in rig.status):
            raise RuntimeError(f"controller never tracked:\n{node.log()[-2000:]}")
        n0, t_end = len(rig.status), time.monotonic() + seconds
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        statuses = rig.status[n0:]
        vals = [v for v in (diagnostic_values(d, "/ibvs_rcm_controller") for d in seen) if v]
        last = vals[-1] if vals else {}
        comp = np.array([s.compute_ms for s in statuses])
        return dict(diag=last, cycles=len(statuses), tracking=sum(s.mode == 1 for s in statuses),
                    status_compute=_pct(comp) if len(comp) else [math.nan] * 3)
    finally:
        rig.node.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)
        node.stop()


# ------------------------------------------------------------------ report
def _row(name, v, width=44):
    return f"  {name:<{width}s} {v[0]:9.3f} {v[1]:9.3f} {v[2]:9.3f}"


def _cells(vals) -> str:
    return "   ".join(f"{v[0]:9.3f} {v[1]:9.3f} {v[2]:9.3f}" for v in vals)


def report(res: dict, dds: dict, meta: dict) -> str:
    L = [
        "lapcam controller cycle benchmark (scripts/bench_controller.py), before and after issue 14",
        f"date:     {meta['date']}",
        f"machine:  nproc={os.cpu_count()}, CPU: {_cpu_model()}, {platform.system()} {platform.release()}",
        f"python:   {platform.python_version()}, numpy {np.__version__}",
        f"command:  {meta['cmd']}",
        f"before:   git {meta['before_ref']}; after: this tree ({meta['after_ref']}); both build the core from config/",
        f"load average (1/5/15 min, uptime) before: {meta['load_before']}, after: {meta['load_after']}",
        "note:     other developers share this 2-core machine and run their own jobs: CPU time of the",
        "          thread is the primary compute figure (preemption excluded); wall time and the period",
        "          error include that interference.",
        f"loop:     {meta['seconds']:g} s at {meta['rate']:g} Hz per configuration, each in its own process, "
        f"SCHED_FIFO {meta['realtime']} when granted;",
        "          the cycle = the inputs (joint state, CameraInfo, tool tip) + ControllerCore.step",
        "",
    ]
    names = [n for n in res if not n.startswith("_")]
    head = f"  {'(ms; p50 p99 max)':<44s} " + "   ".join(f"{n:>29s}" for n in names)
    for cond in ("idle", "hogs"):
        title = "idle (no load of ours)" if cond == "idle" else f"with {meta['hogs']} CPU-bound processes beside it"
        L += [f"== paced 100 Hz loop, {title}", head]
        for kind, label in (("cpu", "CPU"), ("wall", "wall")):
            L.append(f"  {label + ' ' + STAGE_NAMES['total']:<44s} " + _cells(res[n][cond][kind]["total"] for n in names))
        L.append(f"  {'period error |period - 10 ms|':<44s} " + _cells(res[n][cond]["period_err"] for n in names))
        L.append("  " + "; ".join(f"{n}: overruns {res[n][cond]['overruns']}, preempted {res[n][cond]['invol_cs']}x, "
                                  f"QP ok {res[n][cond]['qp_ok']}/{res[n][cond]['steps']}, tracking "
                                  f"{res[n][cond]['tracking']}" for n in names))
        L.append("  sleep: " + "; ".join(f"{n}: {res[n][cond]['sleep_how']}, loop thread "
                                        f"{100 * res[n][cond].get('loop_share', math.nan):.1f} % of a core" for n in names))
        L.append("  before/after, CPU p99 of the cycle: " + ", ".join(
            f"{res[names[0]][cond]['cpu']['total'][1] / max(res[n][cond]['cpu']['total'][1], 1e-9):.1f}x ({n})"
            for n in names[1:]))
        L.append("")
    fx = res.get("_fixed")
    if fx:
        L += ["== reference: a fixed synthetic workload (small numpy products + Python scalar code, no controller),",
              "   in its own process, paced three ways: how much slower the same work runs after a sleep on this machine",
              f"  {'(ms; p50 p99 max)':<44s} " + "   ".join(f"{k:>29s}" for k in fx)]
        L.append(f"  {'CPU of the fixed work':<44s} " + _cells(v["cpu"] for v in fx.values()))
        bb = fx["back to back"]["cpu"]
        L.append("  slept / back to back: p50 " + f"{fx['slept (SCHED_FIFO)']['cpu'][0] / max(bb[0], 1e-9):.2f}x, p99 "
                 f"{fx['slept (SCHED_FIFO)']['cpu'][1] / max(bb[1], 1e-9):.2f}x; the controller's (after:daqp, idle vs "
                 "back to back) below in 'targets'")
        L.append("")
    sp = {n: res[n]["spin"] for n in names if "spin" in res[n]}
    if sp:
        L += ["== paced 100 Hz loop, idle, each deadline awaited by polling the clock instead of sleeping "
              "(normal scheduling: a FIFO poller would be throttled)",
              "   the same cycles; the core never idles between them: whether a halted vCPU's wake-up is what",
              "   separates the slept loop from back to back (a ratio near 1 below says it is not)",
              f"  {'(ms; p50 p99 max)':<44s} " + "   ".join(f"{n:>29s}" for n in sp)]
        L.append(f"  {'CPU ' + STAGE_NAMES['total']:<44s} " + _cells(v["cpu"]["total"] for v in sp.values()))
        L.append(f"  {'period error |period - 10 ms|':<44s} " + _cells(v["period_err"] for v in sp.values()))
        L.append("  " + "; ".join(f"{n}: overruns {v['overruns']}, QP ok {v['qp_ok']}/{v['steps']}" for n, v in sp.items()))
        L.append("")
    L += ["== back to back, no sleep (warm caches; CPU time; stages timed by wrappers round the core's "
          "kin.update, law.compute, filter.filter)", head]
    for st in HOT:
        L.append(f"  {'CPU ' + STAGE_NAMES[st]:<44s} " + _cells(res[n]["hot"]["cpu"][st] for n in names))
    L.append("")
    L.append("  child notes: " + " | ".join(f"{n}: {', '.join(res[n]['idle']['notes'])}" for n in names))
    a, b = res[names[1]], res[names[0]]   # after (daqp) and before
    qf = np.abs(np.array(res[names[1]]["idle"]["q_final"]) - np.array(res[names[-1]]["idle"]["q_final"])).max()
    L.append(f"  closed loop: pixel error p50 {a['idle']['px_p50']:.1f} px (before {b['idle']['px_p50']:.1f}); "
             f"max RCM error {a['idle']['rcm_max_mm']:.3f} mm (before {b['idle']['rcm_max_mm']:.3f}); filter's own "
             f"check max {a['idle']['qp_viol_max']:.2e}; final q daqp vs osqp differ by {qf:.2e} rad")
    L.append("")
    if dds:
        L.append(f"== DDS: the controller node (wall time) against a 100 Hz fake rig, {meta['dds']:g} s each; "
                 "figures from its /diagnostics")
        for n, d in dds.items():
            v = d["diag"]
            L.append(f"  {n:<8s} cycles {d['cycles']} (tracking {d['tracking']}); compute wall p50/p99 "
                     f"{v.get('compute_ms_p50', '?')}/{v.get('compute_ms_p99', '?')} ms, CPU p50/p99 "
                     f"{v.get('compute_cpu_ms_p50', 'n/a')}/{v.get('compute_cpu_ms_p99', 'n/a')} ms; period p50/p99 "
                     f"{v.get('period_ms_p50', '?')}/{v.get('period_ms_p99', '?')} ms; missed {v.get('missed_deadlines', '?')}; "
                     + "; ".join(x for x in (f"loop: {v.get('loop', '?')}", v.get("scheduling", ""),
                                             v.get("memory", "")) if x))
        L.append("  (not the demo stack: the node alone with its inputs at 100 Hz)")
        L.append("")
    ai, ah = res[names[1]]["idle"], res[names[1]]["hogs"]
    reps = res[names[1]].get("idle_repeats") or [ai["cpu"]["total"][1]]
    rep_med = float(np.median(reps))
    L.append(f"== {names[1]}, paced idle loop run {len(reps)} times (each its own process, {meta['seconds']:g} s): "
             "CPU p99 of the whole cycle per run (ms)")
    off = res[names[1]].get("idle_repeats_no_early_wake") or []
    off1 = res[names[1]].get("idle_no_early_wake")
    rows = [("as configured", reps, ai)] + ([("early wake off (loop.wake_early_s 0)", off, off1)] if off else [])
    for label, vals, one in rows:
        L.append(f"  {label:<38s} " + ", ".join(f"{v:.3f}" for v in vals) + f"; median {float(np.median(vals)):.3f}, "
                 f"min {min(vals):.3f}, max {max(vals):.3f}; loop thread {100 * one.get('loop_share', math.nan):.1f} % "
                 f"of a core, period error p99 {one['period_err'][1]:.3f} ms")
    if off:
        L.append(f"  early wake off / as configured, median CPU p99: {float(np.median(off)) / max(rep_med, 1e-9):.2f}x "
                 f"(interleaved runs; sleep as configured: {ai['sleep_how']})")
    L.append("")
    tgt = [(f"whole-cycle CPU p99 < 0.5 ms (idle, median of {len(reps)} runs)", rep_med, 0.5),
           ("period error p99 < 1 ms (idle)", ai["period_err"][1], 1.0),
           ("period error p99 < 2 ms (two hogs)", ah["period_err"][1], 2.0)]
    if "after" in dds:
        try:
            tgt.append(("DDS node compute p99 < 2 ms (CPU)", float(dds["after"]["diag"]["compute_cpu_ms_p99"]), 2.0))
            tgt.append(("DDS node compute p99 < 2 ms (wall)", float(dds["after"]["diag"]["compute_ms_p99"]), 2.0))
        except (KeyError, ValueError):
            pass
    L.append(f"targets ({names[1]}):")
    for label, v, lim in tgt:
        L.append(f"  {label:<40s} {'met' if v < lim else 'NOT met'} ({v:.3f} ms)")
    if names[1] in sp:
        v = sp[names[1]]["cpu"]["total"][1]
        L.append(f"  (reference, not the target: CPU p99 {v:.3f} ms idle with the deadline polled, "
                 f"{v / max(ai['cpu']['total'][1], 1e-9):.2f}x the slept loop's)")
    hot = res[names[1]]["hot"]["cpu"]["total"]
    L.append(f"  (controller slept idle / back to back: p50 {ai['cpu']['total'][0] / max(hot[0], 1e-9):.2f}x, "
             f"p99 {ai['cpu']['total'][1] / max(hot[1], 1e-9):.2f}x)")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="paced loop per configuration and load")
    ap.add_argument("--rate", type=float, default=100.0, help="Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound processes for the loaded runs")
    ap.add_argument("--before", default=BEFORE_REF, help="git ref of the 'before' code")
    ap.add_argument("--dds", type=float, default=30.0, help="seconds of the DDS node run (0: skip)")
    ap.add_argument("--no-dds", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "controller.txt")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--repeats", type=int, default=5,
                    help="runs of the idle paced loop of after:daqp (the target is judged on their median p99: "
                         "on a shared VM one run's p99 varies by 0.2 ms)")
    ap.add_argument("--realtime", type=int, default=50, metavar="PRIO",
                    help="SCHED_FIFO priority of every loop when granted (0: normal scheduling)")
    # child mode (internal)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--backend", default="", help=argparse.SUPPRESS)
    ap.add_argument("--hot", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--spin", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--fixed", default="", help=argparse.SUPPRESS)
    ap.add_argument("--wake-early", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child and args.fixed:
        print(json.dumps(run_fixed(args.seconds, args.rate, args.fixed, args.realtime)))
        return 0
    if args.child:
        r = run(args.seconds, args.rate, args.seed, paced=not args.hot, backend=args.backend or None,
                realtime=args.realtime, spin=args.spin, wake_early=args.wake_early)
        print(json.dumps(r))
        return 0

    cmd = " ".join(shlex.quote(a) for a in ["python", *sys.argv])
    before = _before_tree(args.before)
    configs = {"before": (before, ["--backend", "daqp"]), "after:daqp": (ROOT, ["--backend", "daqp"]),
               "after:osqp": (ROOT, ["--backend", "osqp"])}
    common = ["--seconds", str(args.seconds), "--rate", str(args.rate), "--seed", str(args.seed),
              "--realtime", str(args.realtime)]
    load_before = _load()
    res: dict = {n: {} for n in configs}
    for n, (code, extra) in configs.items():
        print(f"[bench] {n}: idle", flush=True)
        res[n]["idle"] = _child(code, common + extra)
    # the repeats, interleaved: this tree as configured, and with the early wake off (sleep to the deadline)
    code, extra = configs["after:daqp"]
    reps = res["after:daqp"]["idle_repeats"] = [res["after:daqp"]["idle"]["cpu"]["total"][1]]
    reps_off = res["after:daqp"]["idle_repeats_no_early_wake"] = []
    for k in range(max(1, args.repeats)):
        if k:
            print(f"[bench] after:daqp: idle, repeat {k + 1}/{args.repeats}", flush=True)
            reps.append(_child(code, common + extra)["cpu"]["total"][1])
        print(f"[bench] after:daqp, early wake off: idle, repeat {k + 1}/{args.repeats}", flush=True)
        off = _child(code, common + extra + ["--wake-early", "0"])
        reps_off.append(off["cpu"]["total"][1])
        if not k:
            res["after:daqp"]["idle_no_early_wake"] = off
    for n in ("after:daqp",):
        print(f"[bench] {n}: idle, polled deadlines", flush=True)
        code, extra = configs[n]
        res[n]["spin"] = _child(code, common[:-1] + ["0", "--spin"] + extra)
    res["_fixed"] = {}
    for label, pacing in (("slept (SCHED_FIFO)", "slept"), ("polled", "polled"), ("back to back", "b2b")):
        print(f"[bench] fixed workload: {pacing}", flush=True)
        res["_fixed"][label] = _child(ROOT, ["--seconds", str(min(args.seconds, 10.0)), "--rate", str(args.rate),
                                             "--realtime", str(args.realtime), "--fixed", pacing])
    with Hogs(args.hogs):
        for n, (code, extra) in configs.items():
            print(f"[bench] {n}: {args.hogs} hogs", flush=True)
            res[n]["hogs"] = _child(code, common + extra)
    for n, (code, extra) in configs.items():
        print(f"[bench] {n}: back to back", flush=True)
        res[n]["hot"] = _child(code, ["--seconds", "5", "--rate", str(args.rate), "--seed", str(args.seed),
                                      "--realtime", "0", "--hot"] + extra)
    dds = {}
    if args.dds > 0 and not args.no_dds:
        for n, code in (("before", before), ("after", ROOT)):
            print(f"[bench] DDS {n}", flush=True)
            dds[n] = dds_run(code, args.dds, args.realtime)
    load_after = _load()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no", "--",
                            "lapcam_nodes", "config"], capture_output=True, text=True).stdout.strip()
    meta = dict(date=_dt.datetime.now().astimezone().isoformat(timespec="seconds"), cmd=cmd,
                before_ref=args.before, after_ref=head + (" + uncommitted changes" if dirty else ""),
                load_before=load_before, load_after=load_after, seconds=args.seconds, rate=args.rate,
                realtime=args.realtime, hogs=args.hogs, dds=args.dds)
    text = report(res, dds, meta)
    print(text, end="")
    if not args.no_write:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
