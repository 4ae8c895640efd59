#!/usr/bin/env python3
"""Lens cleaning on the simulator: detection latency, recovery time, pose restoration,
and that mild fog causes no withdrawal.

Runs the closed loop in one process (sim/closed_loop.py: the same cores the nodes
wrap) with blood splatter fixed on the lens from --onset until the scope has been
withdrawn and the cleaning wait is over (the nurse wipes it while the scope is out),
then a separate run with mild fog. Writes benchmarks/cleaning.txt.

    python scripts/eval_cleaning.py [--small] [--no-write]
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lapcam_nodes.core import cleaning as cl  # noqa: E402
from lapcam_nodes.core.params import ros_params  # noqa: E402
from sim.closed_loop import run_closed_loop  # noqa: E402
from sim.effects import LensContamination, SmokeEffect, SmokePuff, Splatter  # noqa: E402


def quat_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="320x240 instead of 640x480")
    ap.add_argument("--onset", type=float, default=4.0)
    ap.add_argument("--coverage", type=float, default=0.4,
                    help="splatter size (soft edges: 0.2 reads as S_cont ~0.10 and 0.3 as 0.11, under tau_cont 0.12)")
    ap.add_argument("--duration", type=float, default=45.0)
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    w, h = (320, 240) if a.small else (640, 480)

    sp = ros_params(ROOT / "config/supervisor.yaml")
    params = cl.CleaningParams(**{k: v for k, v in sp.items() if k in cl.CleaningParams.__dataclass_fields__})
    lens = LensContamination([Splatter(t_on=a.onset, kind="blood", coverage=a.coverage, seed=3)], w, h)

    def dirty_lens(rgb, t, state):
        # The nurse wipes the lens while the scope is out: clean once re-insertion starts.
        if state == cl.REINSERTING and lens.any_active(t):
            lens.clean(t)
        return lens.apply(rgb, t)

    # "sweep": the camera follows the tool, so the scene moves behind the blob (in a still
    # view persistence cannot tell a blob from tissue, and the monitor waits for motion).
    r = run_closed_loop(a.duration, w, h, "sweep", image_filter=dirty_lens, cleaning=params)
    st, t = r.cleaning_state, r.t
    lines = [f"# lens cleaning on the simulator ({datetime.date.today()}, {w}x{h}, nproc {os.cpu_count()})",
             f"# command: python scripts/eval_cleaning.py{' --small' if a.small else ''}",
             f"contamination: blood splatter covering ~{100 * a.coverage:.0f} % of the lens from t = {a.onset:.1f} s; "
             f"cleaning wait = {params.wait_timeout_s:.0f} s (timeout, no confirmation)"]
    started = np.flatnonzero(st != cl.IDLE)
    if started.size == 0:
        lines.append("FAIL: no cleaning sequence started")
    else:
        i0 = started[0]
        restored = np.flatnonzero((np.arange(len(st)) > i0) & (st == cl.VERIFYING))
        done = np.flatnonzero((np.arange(len(st)) > i0) & (st == cl.IDLE))
        detect = t[i0] - a.onset
        lines.append(f"detection latency (onset -> retraction starts): {detect:.2f} s")
        i_ref = i0  # the frame whose joint configuration was stored
        if restored.size:
            i1 = restored[0]
            dp = 1000 * np.linalg.norm(r.camera_xyz[i1] - r.camera_xyz[i_ref])
            da = quat_angle_deg(r.camera_quat[i1], r.camera_quat[i_ref])
            lines.append(f"recovery time (retraction start -> stored pose restored): {t[i1] - t[i0]:.2f} s "
                         f"(target <= 20 s; paper 25 s)")
            lines.append(f"pose restored within {dp:.3f} mm and {da:.3f} deg (target 2 mm, 1 deg)")
        else:
            lines.append("FAIL: the stored pose was never restored")
        if done.size:
            lines.append(f"back to IDLE with F and C recovered after {t[done[0]] - t[i0]:.2f} s")
        lines.append("states visited: " + " -> ".join(
            cl.STATE_NAMES[s] for k, s in enumerate(st) if k == 0 or s != st[k - 1]))
        lines.append(f"max RCM error during the run: {r.rcm_error_mm.max():.3f} mm")

    smoke = SmokeEffect([SmokePuff(t_on=3.0, rise_s=1.0, hold_s=12.0, decay_s=2.0, peak=0.3, subtype="mild",
                                   seed=1)], w, h)
    rf = run_closed_loop(20.0, w, h, "dwell", image_filter=lambda rgb, t, s: smoke.apply(rgb, t),
                         cleaning=params)
    withdrew = bool(np.any(rf.cleaning_state != cl.IDLE))
    lines.append(f"mild smoke (peak veil 0.3 from t = 3 s for 15 s): levels seen {sorted(set(rf.quality_level.tolist()))}, "
                 f"withdrawal: {'YES (fail)' if withdrew else 'no'}; "
                 f"camera moved {1000 * np.ptp(rf.camera_xyz, axis=0).max():.2f} mm")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if not a.no_write:
        (ROOT / "benchmarks").mkdir(exist_ok=True)
        (ROOT / "benchmarks" / "cleaning.txt").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
