#!/usr/bin/env python3
"""Framing two instruments in closed loop: the share of time both tips are in view when the
baseline follows one tool ("primary"), their midpoint, or fits both ("fit").

    python scripts/eval_framing.py [--seconds 60] [--sim-seconds 42] [--out benchmarks/framing.txt] [--no-write]

The loop: the real controller core (controller_from_params from config/, IBVS-RCM law and QP
filter) at 100 Hz drives a kinematic arm (the URDF's kinematics; each cycle q += dt qdot),
and the camera model projects two instrument tips. The tips lie on a plane 80 mm in front
of the home pose's lens; their separation swings between 20 and 140 mm with a 20 s period
(apart, then together), their midpoint drifts by +-10 mm, the first tool is the primary.
Each cycle the core gets the primary tip (set_tool) and both tips (set_instruments), each
only while it is inside the image, as a tracker would report them. What is counted is the
true projection of both tips (inside the image, in front of the lens). No renderer and no
tracker: this measures the framing law and the controller, not detection.

Then the same three modes on the simulator (--sim-seconds > 0): the whole DDS stack
(scripts/sim_stack.sh --scenario spread --small --record, the pybullet renderer at 320x240,
camera_stream, tool_tracker with its two-instrument tracks, the controller with
-p framing.mode:=MODE), two instruments moving 20 -> 110 mm apart and back every 20 s
(sim/scenario.py "spread"); the shares come from the recorded /sim/truth (evaluation only).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run(mode: str, seconds: float, rate: float = 100.0) -> dict:
    from lapcam_nodes.core.camera import CameraModel
    from lapcam_nodes.core.controller import MODE_TRACKING, controller_from_params
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.core.params import ros_params

    robot = ros_params(ROOT / "config" / "robot.yaml")
    robot["urdf_path"] = str(ROOT / robot["urdf_path"])
    flat = ros_params(ROOT / "config" / "controller.yaml")
    flat["framing.mode"] = mode
    cam = CameraModel.from_params(ros_params(ROOT / "config" / "camera.yaml"))
    core = controller_from_params(flat, robot, cam)
    names = list(robot["joint_names"])
    plant = ScopeKinematics(robot["urdf_path"], names)
    q = np.array(robot["initial_joint_positions"], dtype=float)
    plant.update(q)
    R0, c0 = plant.T_cam[:3, :3].copy(), plant.T_cam[:3, 3].copy()
    centre = c0 + R0 @ np.array([0.0, 0.0, 0.08])
    dt = 1.0 / rate
    steps = int(round(seconds * rate))
    both = primary = tracking = 0
    depth = []

    def pixel(P):
        Pc = plant.T_cam[:3, :3].T @ (P - plant.T_cam[:3, 3])
        if Pc[2] <= 0:
            return None
        u, v = (float(x) for x in cam.project(Pc))
        return (u, v) if 0.0 <= u <= cam.width and 0.0 <= v <= cam.height else None

    for k in range(steps):
        t = k * dt
        sep = 0.08 - 0.06 * math.cos(2 * math.pi * t / 20.0)             # 20 mm ... 140 mm
        mid = centre + R0 @ np.array([0.01 * math.sin(2 * math.pi * t / 13.0),
                                      0.01 * math.sin(2 * math.pi * t / 17.0), 0.0])
        tips = [mid - R0 @ np.array([sep / 2, 0.0, 0.0]), mid + R0 @ np.array([sep / 2, 0.0, 0.0])]
        plant.update(q)
        px = [pixel(P) for P in tips]
        both += all(p is not None for p in px)
        primary += px[0] is not None
        core.set_joint_state(t, names, q)
        core.set_camera_info(t, cam.K.ravel(), cam.width, cam.height)
        if px[0] is not None:
            core.set_tool(t, True, px[0][0], px[0][1], 0.9)
        else:
            core.set_tool(t, False, math.nan, math.nan, 0.0)
        core.set_instruments(t, [(True, p[0], p[1], 0.9) for p in px if p is not None])
        out = core.step(t)
        tracking += out.mode == MODE_TRACKING
        depth.append(out.lam)
        q = q + dt * out.qdot
    lam = np.array(depth)
    L = float(robot["scope_length"])
    return dict(both=both / steps, primary=primary / steps, tracking=tracking / steps,
                withdraw_mm=float((np.nanmax(lam) - lam[0]) * L * 1e3),
                advance_mm=float((lam[0] - np.nanmin(lam)) * L * 1e3))


def run_sim(mode: str, seconds: float, work: Path) -> dict:
    """One recorded sim-stack run in this mode; shares from its /sim/truth and status."""
    from lapcam_nodes.core.params import ros_params
    from offline.run_data import load_run

    bag = work / f"bag_{mode}"
    env = dict(os.environ, LAPCAM_LOGDIR=str(work / f"logs_{mode}"))
    out = subprocess.run(["bash", str(ROOT / "scripts" / "sim_stack.sh"), "--scenario", "spread", "--small",
                          "--duration", f"{seconds:g}", "--record", str(bag), "--", "-p", f"framing.mode:={mode}"],
                         cwd=ROOT, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"sim_stack.sh ({mode}) failed:\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    run = load_run(bag)
    tr, st = run.truth, run.status
    two = tr["second_present"].astype(bool)
    inview, second = tr["in_view"].astype(bool), tr["second_in_view"].astype(bool)
    lam = st["lam"][np.isfinite(st["lam"])]
    L = float(ros_params(ROOT / "config" / "robot.yaml")["scope_length"])
    return dict(both=float((inview & second)[two].mean()), primary=float(inview.mean()),
                tracking=float((st["mode"] == 1).mean()), withdraw_mm=float((lam.max() - lam[0]) * L * 1e3),
                advance_mm=float((lam[0] - lam.min()) * L * 1e3))


def _table(res: dict, ratio_label: str) -> list[str]:
    rows = [f"{m:<10s} {100 * r['both']:17.1f}% {100 * r['primary']:15.1f}% {100 * r['tracking']:15.1f}% "
            f"{r['withdraw_mm']:12.1f} mm {r['advance_mm']:9.1f} mm" for m, r in res.items()]
    base = max(res["primary"]["both"], 1e-9)
    return rows + ["", ratio_label + ", ".join(f"{m} {res[m]['both'] / base:.2f}x" for m in ("midpoint", "fit"))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--sim-seconds", type=float, default=42.0, help="per mode on the simulator (0: skip)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "framing.txt")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    res = {m: run(m, a.seconds) for m in ("primary", "midpoint", "fit")}
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    header = (f"{'framing':<10s} {'both tips in view':>18s} {'primary in view':>16s} {'tracking cycles':>16s} "
              f"{'max withdrawal':>15s} {'max advance':>12s}")
    lines = [
        "lapcam framing of two instruments, closed loop (scripts/eval_framing.py)",
        f"date:     {_dt.datetime.now().astimezone().isoformat(timespec='seconds')}, git {head}, nproc {os.cpu_count()}",
        f"command:  {' '.join(shlex.quote(x) for x in ['python', *sys.argv])}",
        f"loop:     {a.seconds:g} s at 100 Hz per mode: controller core + kinematic arm + camera model; tips 20-140 mm",
        "          apart (20 s period) 80 mm in front of the home lens; no renderer, no tracker",
        "",
        header,
    ]
    lines += _table(res, "both tips in view, against following one tool: ")
    if a.sim_seconds > 0:
        with tempfile.TemporaryDirectory(prefix="lapcam_framing_") as work:
            sim = {m: run_sim(m, a.sim_seconds, Path(work)) for m in ("primary", "midpoint", "fit")}
        lines += ["", f"simulator: {a.sim_seconds:g} s per mode, scripts/sim_stack.sh --scenario spread --small "
                  "(DDS stack, renderer, tracker; shares from /sim/truth)",
                  header]
        lines += _table(sim, "simulator, both tips in view against following one tool: ")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if not a.no_write:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
