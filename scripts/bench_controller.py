#!/usr/bin/env python3
"""Wall-clock benchmark of the 100 Hz controller core: kinematics + IBVS-RCM law + QP filter.

Runs the real loop for N seconds on this machine: every period (absolute deadlines
with clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME), so that lateness does not
accumulate) it updates the Pinocchio kinematics at the simulated q, projects a moving
3D target into the image, runs the law and the QP safety filter, and integrates
q += dt qdot (kinematic simulation, no pybullet). Reports the loop period, the
period error |period - dt| and the per-cycle compute split into Jacobians, law and
QP, and writes the table to benchmarks/controller.txt.

    python scripts/bench_controller.py                 # 20 s, writes benchmarks/controller.txt
    nice -n 10 python scripts/bench_controller.py --seconds 5 --no-write
"""
from __future__ import annotations

import argparse
import ctypes
import datetime as _dt
import gc
import math
import os
import platform
import resource
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lapcam_nodes.core.ibvs import IbvsRcmLaw, rcm_jacobian, rcm_point  # noqa: E402
from lapcam_nodes.core.kinematics import ScopeKinematics  # noqa: E402
from lapcam_nodes.core.safety_filter import QpSafetyFilter, SafetyLimits  # noqa: E402

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
EINTR = 4


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _make_sleep_until():
    """sleep_until(t_ns) on CLOCK_MONOTONIC: clock_nanosleep with TIMER_ABSTIME if libc has it."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
        fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
        ts = _Timespec()

        def sleep_until(t_ns: int) -> None:
            ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
            while fn(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == EINTR:
                pass

        return sleep_until, "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)"
    except (OSError, AttributeError):
        def sleep_until(t_ns: int) -> None:
            dt = (t_ns - time.monotonic_ns()) * 1e-9
            if dt > 0:
                time.sleep(dt)

        return sleep_until, "time.sleep(deadline - now) (clock_nanosleep unavailable)"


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


def run(seconds: float, rate: float, seed: int = 0, paced: bool = True) -> dict:
    """The loop; paced=False runs the same cycles back to back (no sleep): the compute
    cost with warm caches, for comparison with the paced (real) loop."""
    robot, cam = _params("robot.yaml"), _params("camera.yaml")
    kin = ScopeKinematics(ROOT / robot["urdf_path"], robot["joint_names"])
    n = kin.n_joints
    f = (cam["height"] / 2.0) / math.tan(math.radians(cam["vertical_fov_deg"]) / 2.0)
    K = np.array([[f, 0.0, cam["width"] / 2.0], [0.0, f, cam["height"] / 2.0], [0.0, 0.0, 1.0]])
    f_d = np.array([cam["width"] / 2.0, cam["height"] / 2.0])
    trocar = np.array(robot["trocar_xyz"], dtype=float)
    dt = 1.0 / rate
    law = IbvsRcmLaw()
    limits = SafetyLimits.from_kinematics(kin, workspace=[(np.array([0.0, 0.0, -1.0]), 0.085)])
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
    t_jac = np.zeros(steps)
    t_law = np.zeros(steps)
    t_qp = np.zeros(steps)
    t_all = np.zeros(steps)
    t_cpu = np.zeros(steps)
    px_err = np.zeros(steps)
    rcm_err = np.zeros(steps)
    qp_ok = np.zeros(steps, dtype=bool)
    qp_kkt = np.zeros(steps, dtype=bool)
    qp_iter = np.zeros(steps)
    sleep_until, sleep_how = _make_sleep_until()
    period_ns = int(round(1e9 / rate))
    overruns = 0

    gc.collect()
    gc.freeze()  # setup objects out of the collector's way; gc itself stays enabled
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns
    ru0 = resource.getrusage(resource.RUSAGE_THREAD)
    deadline = time.monotonic_ns() + period_ns
    for k in range(steps):
        if paced:
            sleep_until(deadline)
        t_wake[k] = time.monotonic_ns()
        c_start = clock()
        cpu_start = cpu_clock()
        t = k * dt
        if k % int(4 * rate) == 0 and k > 0:
            offset = R0 @ np.r_[rng.uniform(-0.025, 0.025, 2), 0.0]
        lam_d = 0.5 if (t // 5) % 2 == 0 else 0.6
        P = centre + offset + R0 @ (0.015 * np.array([math.cos(0.5 * t), math.sin(0.5 * t), 0.0]))

        kin.update(q)                                        # Jacobians
        c_jac = clock()
        Rc, pc = kin.T_cam[:3, :3], kin.T_cam[:3, 3]
        Pc = Rc.T @ (P - pc)
        feat = K[:2, :2] @ (Pc[:2] / Pc[2]) + K[:2, 2]
        out = law.compute(kin, K, feat, f_d, float(Pc[2]), lam, lam_d, trocar)   # law
        c_law = clock()
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)  # QP
        p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
        res = filt.filter(np.r_[out.qdot, out.lam_dot], q, qd, lam, J_rcm, p_rcm, trocar,
                          kin.J_tip, kin.p_tip)
        c_qp = clock()
        qd = res.x[:n]                                        # kinematic simulation
        q = q + dt * qd
        lam = lam + dt * float(res.x[n])
        c_end = clock()
        t_cpu[k] = (cpu_clock() - cpu_start) * 1e-6

        t_jac[k], t_law[k], t_qp[k], t_all[k] = ((c_jac - c_start) * 1e-6, (c_law - c_jac) * 1e-6,
                                                 (c_qp - c_law) * 1e-6, (c_end - c_start) * 1e-6)
        px_err[k] = float(np.linalg.norm(feat - f_d))
        rcm_err[k] = float(np.linalg.norm(p_rcm - trocar))
        qp_ok[k], qp_kkt[k], qp_iter[k] = res.ok, "KKT" in res.status, res.iterations
        deadline += period_ns
        now = time.monotonic_ns()
        if paced and now > deadline:  # overran a whole period: count it and resynchronise
            overruns += 1
            deadline = now + period_ns
    ru1 = resource.getrusage(resource.RUSAGE_THREAD)
    gc.unfreeze()

    period_ms = np.diff(t_wake) * 1e-6
    return dict(
        steps=steps, dt_ms=dt * 1e3, sleep_how=sleep_how, overruns=overruns,
        period=_pct(period_ms), period_err=_pct(np.abs(period_ms - dt * 1e3)),
        jac=_pct(t_jac), law=_pct(t_law), qp=_pct(t_qp), total=_pct(t_all), cpu=_pct(t_cpu),
        invol_cs=ru1.ru_nivcsw - ru0.ru_nivcsw,
        qp_ok=int(qp_ok.sum()), qp_kkt=int(qp_kkt.sum()), qp_iter=_pct(qp_iter),
        px_final=float(px_err[-int(rate):].max()), rcm_max_mm=float(rcm_err.max() * 1e3),
        px_p50=float(np.percentile(px_err, 50)),
    )


def report(r: dict, hot: dict, seconds: float, rate: float, cmd: str, load_before, load_after) -> str:
    def row(name, v):
        return f"  {name:<32s} {v[0]:9.3f} {v[1]:9.3f} {v[2]:9.3f}"

    lines = [
        "lapcam controller core benchmark (scripts/bench_controller.py)",
        f"date:     {_dt.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"machine:  nproc={os.cpu_count()}, CPU: {_cpu_model()}, {platform.system()} {platform.release()}",
        f"python:   {platform.python_version()}, numpy {np.__version__}",
        f"command:  {cmd}",
        f"niceness: {os.nice(0)}; load average (1/5/15 min) before: {load_before}, after: {load_after}",
        "note:     other developers share this 2-core machine and were running their own",
        "          jobs during the measurement; the figures include that interference.",
        f"loop:     {seconds:g} s at {rate:g} Hz ({r['steps']} cycles), sleep = {r['sleep_how']}, "
        f"default scheduler",
        "",
        f"  {'(ms)':<32s} {'p50':>9s} {'p99':>9s} {'max':>9s}",
        row("loop period", r["period"]),
        row(f"period error |period - {r['dt_ms']:g} ms|", r["period_err"]),
        row("compute: Jacobians (kin.update)", r["jac"]),
        row("compute: IBVS-RCM law", r["law"]),
        row("compute: QP filter (incl. J_rcm)", r["qp"]),
        row("compute: whole cycle", r["total"]),
        row("  same, CPU time of the thread", r["cpu"]),
        "",
        f"  overruns (cycle longer than a period): {r['overruns']}; involuntary context switches "
        f"(preempted by other processes) during the loop: {r['invol_cs']}",
        "  (compute rows are wall time; the CPU-time row excludes time the thread was preempted,",
        "   so the gap between the two is the interference from the other jobs)",
        f"  QP solved {r['qp_ok']}/{r['steps']} cycles ({r['qp_kkt']} via the KKT polish); "
        f"OSQP iterations p50 {r['qp_iter'][0]:.0f}, p99 {r['qp_iter'][1]:.0f}, max {r['qp_iter'][2]:.0f}",
        f"  closed loop: pixel error p50 {r['px_p50']:.1f} px (moving target), "
        f"max RCM error {r['rcm_max_mm']:.3f} mm",
        "",
        f"same cycles back to back, no sleep ({hot['steps']} cycles; warm caches, no wake-up cost):",
        row("compute: Jacobians (kin.update)", hot["jac"]),
        row("compute: IBVS-RCM law", hot["law"]),
        row("compute: QP filter (incl. J_rcm)", hot["qp"]),
        row("compute: whole cycle", hot["total"]),
        "  (on this VM a cycle that follows a 9 ms sleep runs several times slower than the",
        "   same cycle back to back: wake-up of the vCPU, caches refilled after other jobs ran)",
        "",
        "targets: p99 compute < 2 ms: " + ("met" if r["total"][1] < 2.0 else "NOT met")
        + f" ({r['total'][1]:.3f} ms); p99 period error < 2 ms: "
        + ("met" if r["period_err"][1] < 2.0 else "NOT met") + f" ({r['period_err'][1]:.3f} ms)",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=100.0, help="Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "controller.txt")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                    help="run under SCHED_FIFO at this priority (as the controller node's realtime_priority)")
    args = ap.parse_args(argv)
    if args.realtime:
        from lapcam_nodes.common import set_realtime_priority
        print(set_realtime_priority(args.realtime))
    cmd = " ".join(shlex.quote(a) for a in ["python", *sys.argv])
    if os.nice(0) > 0:
        cmd = f"nice -n {os.nice(0)} {cmd}"
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    r = run(args.seconds, args.rate, args.seed)
    load_after = " ".join(f"{x:.2f}" for x in os.getloadavg())
    hot = run(min(args.seconds, 5.0), args.rate, args.seed, paced=False)
    text = report(r, hot, args.seconds, args.rate, cmd, load_before, load_after)
    print(text, end="")
    if not args.no_write:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
