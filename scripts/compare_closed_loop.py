#!/usr/bin/env python3
"""Closed-loop comparison on held-out simulated procedures: the full system (direction
predictor + IBVS-RCM controller), the reactive IBVS baseline, and a human camera-assistant
model (sim/assistant_model.py), on the same scenarios (same seed: same anatomy, instrument
paths, smoke), with the paper's metrics (offline/metrics.py).

    python scripts/compare_closed_loop.py --model lapcam_nodes/models/direction_model.pt \
        --seeds 100,101 --duration 90          # writes benchmarks/closed_loop_compare.txt + .json + figure

Arms (all through the product's ControllerCore and QP safety filter, 100 Hz, camera 15 fps):
  full      mode predictor; the predictor runs at 10 Hz on the rendered frame (smoke and tissue
            deformation included), the classical tool tracker gives the feature
  full+reactive  the same predictor with the controller in baseline mode: the arbitration's
            "predictor direction > reactive baseline": non-zero directions drive, a predicted
            hold leaves the view to the reactive centring
  reactive  mode baseline: centre the tracked tool tip, hold the depth
  human     the assistant model: the expert's decisions with human delay, overshoot, fatigue;
            its hand tremor and sway added to the joint velocities (keeping the trocar point)
  expert    (--expert) the privileged expert that made the training data, for reference
Scenarios: the procedure generator's scripts for held-out seeds (never trained or tuned on),
with a fixed task list without lens contamination (the cleaning sequence is not in this
in-process loop; see docs/predictor.md).
Metrics: e_cen (px, tip to principal point, frames with the tip in view), image shaking S
(KLT, px/frame), time to target (each time the tip leaves the target zone, 10 % of the width
from the centre, or is lost: time until it is back inside for 0.5 s; "targets reached" counts
the recoveries),
e_depth on the working distance against the task's preferred distance (mm and relative),
R (>= 4 Hz, printed and mean-removed), pose jitter J (RMS, 2 Hz Butterworth), tip in view.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from offline.provenance import git_commit
from sim.assistant_model import ARMS, TASKS, run_arm

ROOT = Path(__file__).resolve().parents[1]
CODE_PATHS = ("lapcam_nodes", "sim", "offline", "scripts", "config")   # what the figures depend on ("+dirty")


KEYS = [("e_cen_px", "e_cen (px)", "{:.1f}"), ("S_px", "S (px/frame)", "{:.3f}"),
        ("time_to_target_s", "time to target (s)", "{:.2f}"), ("targets_reached", "targets reached", "{}"),
        ("e_depth_mm", "e_depth (mm)", "{:.1f}"), ("e_depth_rel", "e_depth relative", "{:.3f}"),
        ("R_paper", "R (printed, mean axis)", "{:.2e}"), ("R_mean_removed", "R (mean removed)", "{:.3f}"),
        ("J_m_s", "J (m/s, RMS)", "{:.2e}"), ("tip_in_view", "tip in view", "{:.3f}")]


def summarise(runs: list[dict], arms: list[str]) -> dict:
    out = {}
    for a in arms:
        rs = [r for r in runs if r["arm"] == a]
        out[a] = {}
        for k, _, _ in KEYS:
            if k == "targets_reached":
                n = [tuple(map(int, r[k].split("/"))) for r in rs]
                out[a][k] = f"{sum(x for x, _ in n)}/{sum(y for _, y in n)}"
            else:
                vals = [float(r[k]) for r in rs if r[k] == r[k]]     # NaN: not reached in that run
                out[a][k] = float(np.mean(vals)) if vals else math.nan
    return out


def rel(a: float, b: float) -> str:
    return f"{100 * (a - b) / b:+.1f} %" if b and b == b and a == a else "  -  "


def report(runs: list[dict], summary: dict, args) -> str:
    arms = list(summary)
    L = [f"# Closed loop on held-out simulated procedures: seeds {args.seeds}, {args.duration:.0f} s each, "
         f"{args.width}x{args.height} at 15 fps, control 100 Hz",
         f"# written by scripts/compare_closed_loop.py on {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC; "
         f"model {args.model} (quantize {args.quantize}, min_axis_prob {args.min_axis_prob})",
         f"# tasks {', '.join(TASKS)} (cut at the duration); paper margins vs human: e_cen -35.26 %, S -62.33 %",
         *(f"# merged: {m}; run here: arms {args.arms}" for m in getattr(args, "merged", [])),
         *([f"# run here with controller settings {json.dumps(args.overrides)} (arm names + {args.tag!r})"]
           if getattr(args, "overrides", None) else []), "",
         f"  {'metric':<26s}" + "".join(f"{a:>18s}" for a in arms)
         + "".join(f"   {f_arm + ' vs hum/react':>19s}" for f_arm in arms if f_arm.startswith("full"))]
    for k, name, f in KEYS:
        row = f"  {name:<26s}" + "".join(f"{f.format(summary[a][k]):>18s}" for a in arms)
        if k != "targets_reached":
            for f_arm in [x for x in summary if x.startswith("full")]:
                row += f"   {rel(summary[f_arm][k], summary.get('human', {}).get(k, math.nan)):>9s}" \
                       f" {rel(summary[f_arm][k], summary.get('reactive', {}).get(k, math.nan)):>9s}"
        L.append(row)
    L += ["", "Per run:"]
    for r in runs:
        L.append(f"  seed {r['seed']} {r['arm']:<9s} " + ", ".join(f"{n.split(' (')[0]} {f.format(r[k])}"
                                                            for k, n, f in KEYS)
                 + f"  [{r['wall_s']} s wall, code {r.get('code', 'not recorded')}]"
                 + (f"  predictor p50/p99 {r['predictor_latency_ms_p50']:.1f}/{r['predictor_latency_ms_p99']:.1f} ms"
                    if "predictor_latency_ms_p50" in r else "")
                 + (f", predicted zero {r['predicted_zero_share']:.3f} of predictions" if "predicted_zero_share" in r else ""))
    return "\n".join(L) + "\n"


def figure(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = sorted({r["seed"] for r in runs})
    fig, ax = plt.subplots(2, len(seeds), figsize=(6.5 * len(seeds), 6), squeeze=False)
    for j, s in enumerate(seeds):
        for r in (r for r in runs if r["seed"] == s and "trace" in r):
            tr = r["trace"]
            ax[0, j].plot(tr["t"], tr["err"], lw=0.8, label=r["arm"])
            ax[1, j].plot(tr["t"], 1e3 * np.asarray(tr["z"]), lw=0.8, label=r["arm"])
        ax[1, j].plot(tr["t"], 1e3 * np.asarray(tr["zdes"]), "k:", lw=1, label="task distance")
        ax[0, j].set_title(f"seed {s}: tip to image centre (px)")
        ax[1, j].set_title("working distance (mm)")
        ax[1, j].set_xlabel("t (s)")
        ax[0, j].legend(fontsize=7)
        ax[1, j].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="lapcam_nodes/models/direction_model.pt")
    ap.add_argument("--quantize", default="none")
    ap.add_argument("--min-axis-prob", type=float, default=None, help="default: the node's (config/predictor.yaml)")
    ap.add_argument("--arms", default=",".join(ARMS), help="NAME[@min_axis_prob],...")
    ap.add_argument("--merge", type=Path, action="append", default=[],
                    help="add the runs of an earlier .json of this script to the table (same scenarios)")
    ap.add_argument("--drop", action="append", default=[], help="leave this arm of a merged file out")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a controller parameter (config/controller.yaml name; VALUE as JSON, else a string) "
                         "for every arm run here")
    ap.add_argument("--tag", default="", help="appended to the names of the arms run here (with --set)")
    ap.add_argument("--seeds", default="100,101")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--expert", action="store_true", help="also run the privileged expert (reference)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "closed_loop_compare.txt")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "predictor" / "closed_loop.png")
    a = ap.parse_args(argv)
    a.overrides = dict(_setting(x) for x in a.set)
    seeds = [int(s) for s in a.seeds.split(",")]
    arms = a.arms.split(",") + (["expert"] if a.expert else [])
    jobs = [(s, arm) for s in seeds for arm in arms]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as pool:
            runs = list(pool.map(_job, [(s, arm, a) for s, arm in jobs]))
    else:
        runs = [_job((s, arm, a)) for s, arm in jobs]
    arms = [x + a.tag for x in arms]
    a.merged = []
    for prev in a.merge:
        old = [r for r in json.loads(prev.read_text())["runs"] if r["arm"] not in a.drop]
        runs = old + runs
        a.merged.append(f"{len(old)} runs of arms {', '.join(dict.fromkeys(r['arm'] for r in old))} "
                        f"from {prev} (as written there)")
        arms = [x for x in dict.fromkeys(r["arm"] for r in old) if x not in arms] + arms
    summary = summarise(runs, arms)
    text = report(runs, summary, a)
    print(text)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    a.out.with_suffix(".json").write_text(json.dumps({"summary": summary, "runs": runs}, indent=1))
    figure(runs, a.figure)
    return 0


def _setting(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise SystemExit(f"--set {text!r}: need KEY=VALUE")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _job(x) -> dict:
    s, arm, a = x
    r = run_arm(s, arm, a.duration, a.model, a.width, a.height, quantize=a.quantize, root=ROOT,
                min_axis_prob=a.min_axis_prob, overrides=a.overrides)
    r["arm"] += a.tag
    if a.overrides:
        r["overrides"] = a.overrides
    code = git_commit(*CODE_PATHS)
    r["code"] = code[:12] + code[40:]                        # short hash (+dirty)
    print(f"seed {s} {arm}: e_cen {r['e_cen_px']:.1f} px, S {r['S_px']:.3f}, in view {r['tip_in_view']:.3f} "
          f"({r['wall_s']} s)", flush=True)
    return r


if __name__ == "__main__":
    raise SystemExit(main())
