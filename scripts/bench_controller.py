#!/usr/bin/env python3
"""Benchmark of the 100 Hz controller cycle: kinematics + IBVS-RCM law + QP filter, before and after.

Every configuration runs in its own child process (same machine, same run): the code of a
git ref from before issue 14 ("before", OSQP only, as the loop ran then) against this
tree with either QP backend ("after": daqp or osqp, GC frozen and disabled with collection
after the cycle, memory locked when granted). Each child runs the real loop: every period
(absolute deadlines, clock_nanosleep TIMER_ABSTIME) it updates the Pinocchio kinematics at
the simulated q, projects a moving 3D target into the image, runs the law and the QP
filter and integrates q += dt qdot. Per stage it measures CPU time of the thread
(time.thread_time_ns: robust to the other jobs on a shared machine) and wall time; the
loop period error |period - dt| comes from the wake-up times. Each configuration runs
idle and again with two CPU-bound processes beside it (--hogs 2). A DDS part (--dds S)
runs the controller node itself (wall time) against a 100 Hz fake rig and reads the
figures the node reports on /diagnostics.

    python scripts/bench_controller.py                    # writes benchmarks/controller.txt
    python scripts/bench_controller.py --seconds 5 --no-write --no-dds
"""
from __future__ import annotations

import argparse
import datetime as _dt
import gc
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
import yaml

ROOT = Path(__file__).resolve().parents[1]
BEFORE_REF = "ef1ade1"   # main before issue 14's controller work
STAGES = ("jac", "law", "qp", "total")
STAGE_NAMES = {"jac": "Jacobians (kin.update)", "law": "IBVS-RCM law", "qp": "QP filter (incl. J_rcm)",
               "total": "whole cycle"}


def _params(name: str) -> dict:
    return yaml.safe_load((ROOT / "config" / name).read_text())["/**"]["ros__parameters"]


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


def run(seconds: float, rate: float, seed: int = 0, paced: bool = True, backend: str | None = None,
        new_rt: bool = False, realtime: int = 0) -> dict:
    """The loop in this process (the child); imports whatever lapcam_nodes sys.path finds first.
    paced=False runs the same cycles back to back (no sleep): the compute with warm caches."""
    from lapcam_nodes.core.ibvs import IbvsRcmLaw, rcm_jacobian, rcm_point
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.core.safety_filter import QpSafetyFilter, SafetyLimits

    notes = []
    robot, cam = _params("robot.yaml"), _params("camera.yaml")
    kin = ScopeKinematics(ROOT / robot["urdf_path"], robot["joint_names"])
    n = kin.n_joints
    f = (cam["height"] / 2.0) / math.tan(math.radians(cam["vertical_fov_deg"]) / 2.0)
    K = np.array([[f, 0.0, cam["width"] / 2.0], [0.0, f, cam["height"] / 2.0], [0.0, 0.0, 1.0]])
    f_d = np.array([cam["width"] / 2.0, cam["height"] / 2.0])
    trocar = np.array(robot["trocar_xyz"], dtype=float)
    dt = 1.0 / rate
    law = IbvsRcmLaw()
    kw = {} if backend is None else {"qp_solver": backend}
    limits = SafetyLimits.from_kinematics(kin, workspace=[(np.array([0.0, 0.0, -1.0]), 0.085)], **kw)
    filt = QpSafetyFilter(n, limits, dt)
    rng = np.random.default_rng(seed)

    q = np.array(robot["initial_joint_positions"], dtype=float)
    kin.update(q)
    lam = float(np.dot(trocar - kin.p_base, kin.p_tip - kin.p_base) / np.sum((kin.p_tip - kin.p_base) ** 2))
    qd = np.zeros(n)
    # Target: a point 80 mm in front of the lens circling at 0.5 rad/s (15 mm radius),
    # jumping by up to 25 mm every 4 s so that the limits bind now and then.
    R0, c0 = kin.T_cam[:3, :3].copy(), kin.T_cam[:3, 3].copy()
    centre = c0 + R0 @ np.array([0.0, 0.0, 0.08])
    offset = np.zeros(3)

    steps = int(round(seconds * rate))
    t_wake = np.zeros(steps, dtype=np.int64)
    wall = {k: np.zeros(steps) for k in STAGES}
    cpu = {k: np.zeros(steps) for k in STAGES}
    px_err = np.zeros(steps)
    rcm_err = np.zeros(steps)
    qp_ok = np.zeros(steps, dtype=bool)
    qp_kkt = np.zeros(steps, dtype=bool)
    qp_iter = np.zeros(steps)
    sleep_until, sleep_how = _make_sleep_until()
    period_ns = int(round(1e9 / rate))
    overruns = 0
    if realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
            notes.append(f"SCHED_FIFO {realtime}")
        except OSError as e:
            notes.append(f"SCHED_FIFO {realtime} NOT granted ({e})")
    guard = None
    if new_rt:
        from lapcam_nodes.core.realtime import GcGuard, lock_memory
        notes.append(lock_memory())
        guard = GcGuard(dt, 1.0, 60.0)
        guard.start()
        notes.append("GC frozen + disabled, young collection after a cycle once a second")
    else:
        gc.collect()
        gc.freeze()  # (the old bench: setup objects out of the collector's way; gc itself enabled)
        notes.append("GC enabled (setup frozen)")
    # warm-up (every configuration alike): first calls load LAPACK paths and allocate BLAS
    # buffers (prefaulted under mlockall), which is start-up, not the cycle
    for _ in range(20):
        kin.update(q)
        w_out = law.compute(kin, K, f_d + 30.0, f_d, 0.08, lam, lam, trocar)
        filt.filter(np.r_[w_out.qdot, w_out.lam_dot], q, qd, lam,
                    rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam),
                    rcm_point(kin.p_base, kin.p_tip, lam), trocar, kin.J_tip, kin.p_tip)
    filt = QpSafetyFilter(n, limits, dt)     # a fresh filter: no warm start carried over
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns
    ru0 = resource.getrusage(resource.RUSAGE_THREAD)
    deadline = time.monotonic_ns() + period_ns
    for k in range(steps):
        if paced:
            sleep_until(deadline)
        t_wake[k] = time.monotonic_ns()
        c0_, u0 = clock(), cpu_clock()
        t = k * dt
        if k % int(4 * rate) == 0 and k > 0:
            offset = R0 @ np.r_[rng.uniform(-0.025, 0.025, 2), 0.0]
        lam_d = 0.5 if (t // 5) % 2 == 0 else 0.6
        P = centre + offset + R0 @ (0.015 * np.array([math.cos(0.5 * t), math.sin(0.5 * t), 0.0]))

        kin.update(q)                                        # Jacobians
        c1, u1 = clock(), cpu_clock()
        Rc, pc = kin.T_cam[:3, :3], kin.T_cam[:3, 3]
        Pc = Rc.T @ (P - pc)
        feat = K[:2, :2] @ (Pc[:2] / Pc[2]) + K[:2, 2]
        out = law.compute(kin, K, feat, f_d, float(Pc[2]), lam, lam_d, trocar)   # law
        c2, u2 = clock(), cpu_clock()
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)  # QP
        p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
        res = filt.filter(np.r_[out.qdot, out.lam_dot], q, qd, lam, J_rcm, p_rcm, trocar,
                          kin.J_tip, kin.p_tip)
        c3, u3 = clock(), cpu_clock()
        qd = res.x[:n]                                        # kinematic simulation
        q = q + dt * qd
        lam = lam + dt * float(res.x[n])
        c4, u4 = clock(), cpu_clock()
        if guard is not None:
            guard.after_cycle()                               # after the cycle's output: not timed
        for d, (a0, a1, a2, a3, a4), sc in ((wall, (c0_, c1, c2, c3, c4), 1e-6), (cpu, (u0, u1, u2, u3, u4), 1e-6)):
            d["jac"][k], d["law"][k], d["qp"][k], d["total"][k] = ((a1 - a0) * sc, (a2 - a1) * sc,
                                                                   (a3 - a2) * sc, (a4 - a0) * sc)
        px_err[k] = float(np.linalg.norm(feat - f_d))
        rcm_err[k] = float(np.linalg.norm(p_rcm - trocar))
        qp_ok[k], qp_kkt[k], qp_iter[k] = res.ok, "KKT" in res.status, res.iterations
        deadline += period_ns
        now = time.monotonic_ns()
        if paced and now > deadline:  # overran a whole period: count it and resynchronise
            overruns += 1
            deadline = now + period_ns
    ru1 = resource.getrusage(resource.RUSAGE_THREAD)
    if guard is not None:
        guard.stop()
        notes.append(f"GC collections after cycles: max {guard.max_ms:.3f} ms")
    else:
        gc.unfreeze()

    period_ms = np.diff(t_wake) * 1e-6
    return dict(
        steps=steps, dt_ms=dt * 1e3, sleep_how=sleep_how, overruns=overruns, notes=notes,
        period=_pct(period_ms), period_err=_pct(np.abs(period_ms - dt * 1e3)),
        wall={k: _pct(v) for k, v in wall.items()}, cpu={k: _pct(v) for k, v in cpu.items()},
        invol_cs=ru1.ru_nivcsw - ru0.ru_nivcsw,
        qp_ok=int(qp_ok.sum()), qp_kkt=int(qp_kkt.sum()), qp_iter=_pct(qp_iter),
        rcm_max_mm=float(rcm_err.max() * 1e3), px_p50=float(np.percentile(px_err, 50)),
        q_final=q.tolist(),
    )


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


def _make_sleep_until():
    """sleep_until(t_ns) on CLOCK_MONOTONIC: clock_nanosleep with TIMER_ABSTIME if libc has it
    (the bench's own pacing, the same for every child, so it is not taken from the tree measured)."""
    import ctypes

    class _Timespec(ctypes.Structure):
        _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]

    try:
        fn = ctypes.CDLL("libc.so.6", use_errno=True).clock_nanosleep
        fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
        ts = _Timespec()

        def sleep_until(t_ns: int) -> None:
            ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
            while fn(1, 1, ctypes.byref(ts), None) == 4:   # CLOCK_MONOTONIC, TIMER_ABSTIME, EINTR
                pass

        return sleep_until, "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)"
    except (OSError, AttributeError):
        def sleep_until(t_ns: int) -> None:
            dt = (t_ns - time.monotonic_ns()) * 1e-9
            if dt > 0:
                time.sleep(dt)

        return sleep_until, "time.sleep(deadline - now)"


def dds_run(code: Path, seconds: float, realtime: int) -> dict:
    """The controller node itself (wall time) in its own process, code from `code`, against a
    100 Hz fake arm/camera/tracker (tests/test_controller_dds.FakeRig); the figures are the ones the
    node reports on /diagnostics at the end (its own last-minute window)."""
    sys.path.insert(0, str(ROOT / "tests"))
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from lapcam_nodes.common import diagnostic_values
    from lapcam_nodes.launch import NodeProcess, claim_domain_id, ros_env
    from test_controller_dds import FakeRig

    env = ros_env(claim_domain_id())
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                             "FASTRTPS_DEFAULT_PROFILES_FILE")})
    logs = Path(tempfile.mkdtemp(prefix="bench_dds_"))
    # (not `python -m`: that puts the working directory, this tree, ahead of `code`)
    boot = (f"import sys; sys.path.insert(0, {str(code)!r}); "
            "from lapcam_nodes.ibvs_rcm_controller import main; main()")
    node = NodeProcess([sys.executable, "-c", boot, "--ros-args",
                        "--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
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


def report(res: dict, dds: dict, meta: dict) -> str:
    L = [
        "lapcam controller cycle benchmark (scripts/bench_controller.py), before and after issue 14",
        f"date:     {meta['date']}",
        f"machine:  nproc={os.cpu_count()}, CPU: {_cpu_model()}, {platform.system()} {platform.release()}",
        f"python:   {platform.python_version()}, numpy {np.__version__}",
        f"command:  {meta['cmd']}",
        f"before:   git {meta['before_ref']} (OSQP, old code); after: this tree ({meta['after_ref']})",
        f"load average (1/5/15 min) before: {meta['load_before']}, after: {meta['load_after']}",
        "note:     other developers share this 2-core machine and were running their own jobs",
        "          (load 5-10): CPU time of the thread is the primary compute figure (preemption",
        "          excluded); wall time and the period error include that interference.",
        f"loop:     {meta['seconds']:g} s at {meta['rate']:g} Hz per configuration, each in its own process, "
        f"sleep = clock_nanosleep TIMER_ABSTIME, SCHED_FIFO {meta['realtime']} when granted",
        "",
    ]
    names = list(res)
    for cond in ("idle", "hogs"):
        title = "idle (no load of ours)" if cond == "idle" else f"with {meta['hogs']} CPU-bound processes beside it"
        L.append(f"== paced 100 Hz loop, {title}")
        L.append(f"  {'(ms; p50 p99 max)':<44s} " + "   ".join(f"{n:>29s}" for n in names))
        for kind, label in (("cpu", "CPU"), ("wall", "wall")):
            for st in STAGES:
                cells = []
                for n in names:
                    v = res[n][cond][kind][st]
                    cells.append(f"{v[0]:9.3f} {v[1]:9.3f} {v[2]:9.3f}")
                L.append(f"  {label + ' ' + STAGE_NAMES[st]:<44s} " + "   ".join(cells))
        for key, label in (("period_err", "period error |period - 10 ms|"),):
            L.append(f"  {label:<44s} " + "   ".join(
                f"{res[n][cond][key][0]:9.3f} {res[n][cond][key][1]:9.3f} {res[n][cond][key][2]:9.3f}" for n in names))
        L.append("  " + "; ".join(f"{n}: overruns {res[n][cond]['overruns']}, preempted {res[n][cond]['invol_cs']}x, "
                                  f"QP ok {res[n][cond]['qp_ok']}/{res[n][cond]['steps']}, iter p99 "
                                  f"{res[n][cond]['qp_iter'][1]:.0f}" for n in names))
        L.append("  ratios before/after, CPU p99: " + ", ".join(
            f"{STAGE_NAMES[st]} {res[names[0]][cond]['cpu'][st][1] / max(res[n][cond]['cpu'][st][1], 1e-9):.1f}x ({n})"
            for n in names[1:] for st in ("qp", "total")))
        L.append("")
    L.append("== back to back, no sleep (warm caches; CPU time)")
    for st in STAGES:
        L.append(f"  {'CPU ' + STAGE_NAMES[st]:<44s} " + "   ".join(
            f"{res[n]['hot']['cpu'][st][0]:9.3f} {res[n]['hot']['cpu'][st][1]:9.3f} {res[n]['hot']['cpu'][st][2]:9.3f}"
            for n in names))
    L.append("")
    L.append("  child notes: " + " | ".join(f"{n}: {', '.join(res[n]['idle']['notes'])}" for n in names))
    a, b = res[names[-2]], res[names[0]]   # after (daqp) and before
    qf = np.abs(np.array(res[names[-2]]["idle"]["q_final"]) - np.array(res[names[-1]]["idle"]["q_final"])).max()
    L.append(f"  closed loop: pixel error p50 {a['idle']['px_p50']:.1f} px (before {b['idle']['px_p50']:.1f}); "
             f"max RCM error {a['idle']['rcm_max_mm']:.3f} mm (before {b['idle']['rcm_max_mm']:.3f}); "
             f"final q daqp vs osqp differ by {qf:.2e} rad")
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
                     + "; ".join(x for x in (f"loop: {v.get('loop', 'ROS timer (the old node)')}",
                                             v.get("scheduling", ""), v.get("memory", "")) if x))
        L.append("  (not the demo stack: the node alone with its inputs at 100 Hz; the old node reports no CPU time)")
        L.append("")
    ai, ah = res[names[-2]]["idle"], res[names[-2]]["hogs"]
    tgt = [("whole-cycle CPU p99 < 0.5 ms (idle)", ai["cpu"]["total"][1], 0.5),
           ("period error p99 < 1 ms (idle)", ai["period_err"][1], 1.0),
           ("period error p99 < 2 ms (two hogs)", ah["period_err"][1], 2.0)]
    if "after" in dds:
        try:
            tgt.append(("DDS node compute p99 < 2 ms (CPU)", float(dds["after"]["diag"]["compute_cpu_ms_p99"]), 2.0))
            tgt.append(("DDS node compute p99 < 2 ms (wall)", float(dds["after"]["diag"]["compute_ms_p99"]), 2.0))
        except (KeyError, ValueError):
            pass
    L.append(f"targets ({names[-2]}):")
    for label, v, lim in tgt:
        L.append(f"  {label:<40s} {'met' if v < lim else 'NOT met'} ({v:.3f} ms)")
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
    ap.add_argument("--realtime", type=int, default=50, metavar="PRIO",
                    help="SCHED_FIFO priority of every loop when granted (0: normal scheduling)")
    # child mode (internal)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--backend", default="", help=argparse.SUPPRESS)
    ap.add_argument("--new-rt", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--hot", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        r = run(args.seconds, args.rate, args.seed, paced=not args.hot, backend=args.backend or None,
                new_rt=args.new_rt, realtime=args.realtime)
        print(json.dumps(r))
        return 0

    cmd = " ".join(shlex.quote(a) for a in ["python", *sys.argv])
    before = _before_tree(args.before)
    configs = {"before": (before, []), "after:daqp": (ROOT, ["--backend", "daqp", "--new-rt"]),
               "after:osqp": (ROOT, ["--backend", "osqp", "--new-rt"])}
    common = ["--seconds", str(args.seconds), "--rate", str(args.rate), "--seed", str(args.seed),
              "--realtime", str(args.realtime)]
    load_before = _load()
    res: dict = {n: {} for n in configs}
    for n, (code, extra) in configs.items():
        print(f"[bench] {n}: idle", flush=True)
        res[n]["idle"] = _child(code, common + extra)
    with Hogs(args.hogs):
        for n, (code, extra) in configs.items():
            print(f"[bench] {n}: {args.hogs} hogs", flush=True)
            res[n]["hogs"] = _child(code, common + extra)
    for n, (code, extra) in configs.items():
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
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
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
