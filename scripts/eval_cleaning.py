#!/usr/bin/env python3
"""Lens cleaning on the simulator and the real clip: detection latency against splatter
coverage, false withdrawals on clean views, recovery and restored pose, mild smoke.

1. Latency table (blood and fat, 10-50 % of the image, moving and still view).  The
   clean closed loop (sim/closed_loop.py) is recorded once per view ("moving": the
   sweep scenario, splatter landing at 9 s while the camera pans; "still": the dwell
   scenario, landing at 4 s, the camera at rest), the splatter (sim/effects.py) is
   drawn on the recorded frames and the frames go through ViewQualityMonitor and
   CleaningSupervisor (the cores the node runs).  Latency = landing -> the sequence
   starts.  Coverage is the share of the image under the splatter (alpha >= 0.5); the
   renderer's ``coverage`` argument overstates it (its ellipses overlap: about 1.8x),
   so the argument is calibrated per case and printed too.
2. Closed-loop runs (the whole sequence, the controller obeying the supervisor) for the
   cases in --full (default: 20 % blood moving, 20 % fat still, 50 % blood still, 50 %
   fat moving; --full all runs all 20): latency, recovery time, restored pose error.
3. Mild smoke (peak veil 0.3, still view): no withdrawal.
4. False withdrawals on clean views: the real clip (../shared/realdata, every frame),
   the recorded clean moving and still runs, and simulated procedures (--procedures
   DIR: bags from scripts/generate_procedures.py; frames outside their truth.json
   contamination intervals, 3 s margins).  Any withdrawal is listed with its frames.

    python scripts/eval_cleaning.py [--small] [--full all|none|kind:cov:view,...]
        [--procedures DIR ...] [--no-write]

Writes benchmarks/cleaning.txt.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from lapcam_nodes.core import cleaning as cl
from lapcam_nodes.core.params import ros_params
from lapcam_nodes.core.view_quality import CONTAMINATED, ViewQualityMonitor, ViewQualityParams
from sim.closed_loop import run_closed_loop
from sim.effects import LensContamination, SmokeEffect, SmokePuff, Splatter

KINDS = ("blood", "fat")
COVERAGES = (0.1, 0.2, 0.3, 0.4, 0.5)
VIEWS = {"moving": ("sweep", 9.0), "still": ("dwell", 4.0)}   # scenario, landing time (s)
DEFAULT_FULL = "blood:0.2:moving,fat:0.2:still,blood:0.5:still,fat:0.5:moving"
SEED = 3
REALCLIP = ROOT.parent / "shared" / "realdata" / "cholec_smoke_1000f_256px.mp4"
POSE = ((0.65, 0.0, 0.1), (0.0, 0.0, 0.0, 1.0))  # replay: the supervisor's trigger needs a valid pose


class Lines(list):
    """The report's lines, echoed as they come (a long run shows its progress)."""

    def append(self, line: str) -> None:
        print(line, flush=True)
        super().append(line)


def quat_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def true_coverage(lens: LensContamination, t: float) -> float:
    return float((lens.coverage_map(t) > 0.5).mean())


def calibrated_splatter(kind: str, share: float, t_on: float, w: int, h: int) -> tuple[float, float]:
    """The renderer's ``coverage`` argument whose splatter covers ``share`` of the image
    (alpha >= 0.5), by bisection; returns (argument, share reached)."""
    lo, hi = 0.0, 1.2
    best = (share, 0.0)
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        got = true_coverage(LensContamination([Splatter(t_on, kind, mid, seed=SEED)], w, h), t_on)
        best = (mid, got)
        if got < share:
            lo = mid
        else:
            hi = mid
    return best


def supervisor_params() -> cl.CleaningParams:
    sp = ros_params(ROOT / "config/supervisor.yaml")
    return cl.CleaningParams(**{k: v for k, v in sp.items() if k in cl.CleaningParams.__dataclass_fields__})


def replay(frames, times, params: cl.CleaningParams, vq: ViewQualityParams | None = None):
    """Frames -> monitor -> supervisor trigger (the scope does not move in a replay).
    Returns per-frame S_cont, level and the times a sequence would start."""
    mon = ViewQualityMonitor(vq)
    sup = cl.CleaningSupervisor(params)
    s_cont, levels, starts = [], [], []
    for img, t in zip(frames, times):
        s = mon.update(img, t)
        s_cont.append(s.contamination)
        levels.append(s.level)
        c = sup.update(float(t), int(s.level), 0.55, POSE, False)
        if c.state != cl.IDLE:
            starts.append((float(t), c.reason))
            sup = cl.CleaningSupervisor(params)   # count it, then watch on
            mon.lens_cleaned()
    return np.array(s_cont), np.array(levels), starts


def record_clean(view: str, duration: float, w: int, h: int):
    scen, _ = VIEWS[view]
    frames, times = [], []

    def keep(rgb, t, state):
        frames.append(rgb.copy())
        times.append(t)
        return rgb
    run_closed_loop(duration, w, h, scen, image_filter=keep)
    return frames, np.array(times)


def latency_table(rec, params, w, h, out):
    vq = ViewQualityParams()
    rows = []
    out.append("")
    out.append("## 1. detection latency (replay of the recorded clean closed loop with the splatter drawn on; "
               f"tau_report {vq.tau_report}, tau_cont {vq.tau_cont}, contamination_hold {params.contamination_hold_s} s)")
    out.append("coverage = share of the image under the splatter (alpha >= 0.5); arg = the renderer's coverage argument")
    out.append(f"{'kind':6} {'view':7} {'cover':>6} {'arg':>5} | {'S_cont@+2s':>10} {'reported':>9} {'withdrawal':>11} | target")
    for kind in KINDS:
        for view in VIEWS:
            frames, times = rec[view]
            t_on = VIEWS[view][1]
            for share in COVERAGES:
                arg, got = calibrated_splatter(kind, share, t_on, w, h)
                lens = LensContamination([Splatter(t_on, kind, arg, seed=SEED)], w, h)
                dirty = [lens.apply(f, t) for f, t in zip(frames, times)]
                s_cont, _, starts = replay(dirty, times, params, vq)
                after = [s for s in starts if s[0] >= t_on]
                before = [s for s in starts if s[0] < t_on]
                lat = after[0][0] - t_on if after else math.nan
                rep_i = np.flatnonzero((times >= t_on) & (s_cont >= vq.tau_report))
                rep = times[rep_i[0]] - t_on if rep_i.size else math.nan
                k2 = int(np.searchsorted(times, t_on + 2.0))
                s2 = float(s_cont[min(k2, len(s_cont) - 1)])
                need = "start <= 2.5 s" if share >= 0.2 - 1e-9 else "reported"
                ok = (lat <= 2.5) if share >= 0.2 - 1e-9 else math.isfinite(rep)
                ok = ok and not before
                rows.append(dict(kind=kind, view=view, coverage=round(got, 3), arg=round(arg, 3),
                                 s_cont_2s=round(s2, 3), reported_s=None if math.isnan(rep) else round(rep, 2),
                                 withdrawal_s=None if math.isnan(lat) else round(lat, 2), ok=bool(ok),
                                 false_before=len(before)))
                out.append(f"{kind:6} {view:7} {100 * got:5.1f}% {arg:5.2f} | {s2:10.3f} "
                           f"{'-' if math.isnan(rep) else f'{rep:.2f} s':>9} "
                           f"{'none' if math.isnan(lat) else f'{lat:.2f} s':>11} | {need}: "
                           f"{'ok' if ok else 'MISSED'}" + (f" ({len(before)} start(s) before landing)" if before else ""))
    return rows


def closed_loop_run(kind, share, view, params, w, h, out):
    scen, t_on = VIEWS[view]
    arg, got = calibrated_splatter(kind, share, t_on, w, h)
    lens = LensContamination([Splatter(t_on, kind, arg, seed=SEED)], w, h)

    def dirty_lens(rgb, t, state):
        # The nurse wipes the lens while the scope is out: clean once re-insertion starts.
        if state == cl.REINSERTING and lens.any_active(t):
            lens.clean(t)
        return lens.apply(rgb, t)

    dur = t_on + 2.5 + 22.0 + 3.0
    r = run_closed_loop(dur, w, h, scen, image_filter=dirty_lens, cleaning=params)
    st, t = r.cleaning_state, r.t
    row = dict(kind=kind, view=view, coverage=round(got, 3), arg=round(arg, 3))
    started = np.flatnonzero(st != cl.IDLE)
    if started.size == 0:
        out.append(f"{kind:6} {view:7} {100 * got:5.1f}%: FAIL no sequence started")
        row["fail"] = "no sequence"
        return row
    i0 = started[0]
    restored = np.flatnonzero((np.arange(len(st)) > i0) & (st == cl.VERIFYING))
    done = np.flatnonzero((np.arange(len(st)) > i0) & (st == cl.IDLE))
    row["latency_s"] = round(float(t[i0] - t_on), 2)
    if restored.size:
        i1 = restored[0]
        row["recovery_s"] = round(float(t[i1] - t[i0]), 2)
        row["pose_mm"] = round(float(1000 * np.linalg.norm(r.camera_xyz[i1] - r.camera_xyz[i0])), 3)
        row["pose_deg"] = round(quat_angle_deg(r.camera_quat[i1], r.camera_quat[i0]), 3)
    row["idle_again_s"] = round(float(t[done[0]] - t[i0]), 2) if done.size else None
    if done.size:   # where the scope is when the sequence hands the view back (it servos on while verifying)
        i2 = done[0]
        row["handback_mm"] = round(float(1000 * np.linalg.norm(r.camera_xyz[i2] - r.camera_xyz[i0])), 3)
        row["handback_deg"] = round(quat_angle_deg(r.camera_quat[i2], r.camera_quat[i0]), 3)
    row["states"] = " -> ".join(cl.STATE_NAMES[s] for k, s in enumerate(st) if k == 0 or s != st[k - 1])
    row["rcm_max_mm"] = round(float(r.rcm_error_mm.max()), 3)
    ok = bool(row["latency_s"] <= 2.5 and restored.size and row["pose_mm"] <= 2.0 and row["pose_deg"] <= 1.0
              and row["recovery_s"] <= 20.0 and done.size and row["handback_mm"] <= 2.0 and row["handback_deg"] <= 1.0)
    out.append(f"{kind:6} {view:7} {100 * got:5.1f}% | latency {row['latency_s']:.2f} s | recovery "
               f"{row.get('recovery_s', float('nan')):.2f} s | pose {row.get('pose_mm', float('nan')):.3f} mm "
               f"{row.get('pose_deg', float('nan')):.3f} deg (at hand-back {row.get('handback_mm', float('nan')):.3f} mm "
               f"{row.get('handback_deg', float('nan')):.3f} deg) | IDLE again after {row['idle_again_s']} s | "
               f"RCM max {row['rcm_max_mm']:.3f} mm | {'ok' if ok else 'FAIL'} | {row['states']}")
    row["ok"] = bool(ok)
    return row


def false_withdrawals_frames(name, frames, times, params, out, fps_note=""):
    s_cont, levels, starts = replay(frames, times, params)
    minutes = (times[-1] - times[0]) / 60.0 if len(times) > 1 else 0.0
    line = (f"{name}: {len(times)} frames, {60 * minutes:.1f} s{fps_note}; S_cont max {s_cont.max():.3f} "
            f"(p99 {np.percentile(s_cont, 99):.3f}), frames reported (>= tau_report) "
            f"{int((s_cont >= ViewQualityParams().tau_report).sum())}, CONTAMINATED {int((levels == CONTAMINATED).sum())}, "
            f"withdrawals {len(starts)}")
    out.append(line)
    for t0, why in starts:
        k = int(np.searchsorted(times, t0))
        k0 = int(np.searchsorted(times, t0 - params.trigger_hold_s - 0.8))
        out.append(f"    WITHDRAWAL at t = {t0:.2f} s (frames {k0}-{k}): {why}")
    return minutes, len(starts)


def procedure_bags(dirs):
    for d in dirs:
        for truth in sorted(Path(d).glob("*/truth.json")):
            yield truth.parent, truth


def false_withdrawals_procedures(dirs, params, out):
    """Replay every procedure bag; withdrawals outside its contamination intervals (3 s margins)
    are false, except a severe-fog start inside a severe-smoke event (the designed response to
    SEVERE: listed, not counted).  Returns (clean-lens minutes, false withdrawals, bags, rows)."""
    from offline.events.parse import iter_bag_frames

    total_min, total_n, bags, rows = 0.0, 0, 0, []
    for bag, truth in procedure_bags(dirs):
        tr = json.loads(truth.read_text())
        cont = [(e["t_s"], e["t_e"]) for e in tr["events"] if e["type"] == "contamination"]
        severe = [(e["t_s"], e["t_e"]) for e in tr["events"]
                  if e["type"] == "visibility" and e.get("subtype") == "severe"]
        frames, times = [], []
        try:
            for t, rgb in iter_bag_frames(bag):
                frames.append(rgb)
                times.append(t)
        except Exception as exc:  # an incomplete bag (still being written) is skipped, and said so
            out.append(f"{bag.name}: skipped ({exc})")
            continue
        if len(times) < 2:
            continue
        times = np.array(times)
        t_rel = times - times[0]
        excl = np.zeros(len(times), bool)
        for a, b in cont:
            excl |= (t_rel >= a - 3.0) & (t_rel <= b + 3.0)
        s_cont, levels, starts = replay(frames, times, params)
        outside = [(t0, why) for t0, why in starts if not excl[min(int(np.searchsorted(times, t0)), len(times) - 1)]]

        def in_severe(t0):
            tr0 = t0 - times[0]
            return any(a - 3.0 <= tr0 <= b + 3.0 for a, b in severe)
        expected = [(t0, why) for t0, why in outside if "severely degraded" in why and in_severe(t0)]
        bad = [x for x in outside if x not in expected]
        clean_s = float(np.sum(np.diff(times)[~excl[1:]]))
        total_min += clean_s / 60.0
        total_n += len(bad)
        bags += 1
        n_cont = sum("contaminated" in why for _, why in bad)
        name = f"{bag.parent.name}/{bag.name}"
        s_out = float(s_cont[~excl].max()) if (~excl).any() else 0.0
        rows.append(dict(bag=name, clean_s=round(clean_s, 1), s_cont_max_outside=round(s_out, 3),
                         false=len(bad), false_contamination=n_cont, severe_smoke_starts=len(expected)))
        out.append(f"{name}: {clean_s:.0f} s clean lens (contamination {cont}); S_cont max outside {s_out:.3f}; "
                   f"false withdrawals {len(bad)} ({n_cont} for contamination, {len(bad) - n_cont} for severe fog "
                   f"outside severe smoke); severe-smoke starts (designed response, not counted) {len(expected)}")
        for t0, why in outside:
            k = int(np.searchsorted(times, t0))
            k0 = int(np.searchsorted(times, t0 - params.trigger_hold_s - 0.8))
            tag = "severe smoke (expected)" if (t0, why) in expected else "FALSE WITHDRAWAL"
            out.append(f"    {tag} at t = {t0 - times[0]:.2f} s (frames {k0}-{k}): {why}")
    return total_min, total_n, bags, rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true", help="320x240 instead of 640x480")
    ap.add_argument("--full", default=DEFAULT_FULL, help="closed-loop runs: all, none or kind:coverage:view,...")
    ap.add_argument("--procedures", nargs="*", default=[], help="directories of simulated procedure bags")
    ap.add_argument("--sections", default="1,2,3,4", help="which sections to run (1 latency, 2 closed loop, "
                    "3 smoke, 4 false withdrawals), e.g. 1,2,4")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    w, h = (320, 240) if a.small else (640, 480)
    params = supervisor_params()
    vq = ViewQualityParams()
    t_wall = time.time()
    out = Lines()
    for line in [f"# lens cleaning ({datetime.date.today()}, {w}x{h}, nproc {os.cpu_count()})",
           "# command: python scripts/eval_cleaning.py" + " ".join([""] + (argv if argv is not None else sys.argv[1:])),
           f"# thresholds (config/supervisor.yaml, ViewQualityParams): tau_report {vq.tau_report}, tau_cont "
           f"{vq.tau_cont} (exit {vq.tau_cont_exit}), persist_window_s {vq.persist_window_s} (still), motion_window_s "
           f"{vq.motion_window_s} (moving), contamination_hold_s {params.contamination_hold_s}, trigger_hold_s (severe "
           f"fog) {params.trigger_hold_s}, "
           f"wait_timeout_s {params.wait_timeout_s}"]:
        out.append(line)

    sections = {int(x) for x in a.sections.split(",") if x.strip()}
    rec = {view: record_clean(view, VIEWS[view][1] + 4.0, w, h) for view in VIEWS} if sections & {1, 4} else {}
    lat_rows = latency_table(rec, params, w, h, out) if 1 in sections else []

    out.append("")
    out.append("## 2. closed-loop runs (whole sequence; the lens is wiped while the scope is out, 10 s wait, no "
               "confirmation; pose = camera pose when VERIFYING starts, and when the sequence hands back (IDLE), vs when "
               "it started; target: latency <= 2.5 s, both poses within 2 mm and 1 deg, recovery <= 20 s)")
    if a.full == "all":
        cases = [(k, c, v) for k in KINDS for v in VIEWS for c in COVERAGES if c >= 0.2]
    elif a.full == "none" or 2 not in sections:
        cases = []
    else:
        cases = [(k, float(c), v) for k, c, v in (x.split(":") for x in a.full.split(","))]
    full_rows = [closed_loop_run(k, c, v, params, w, h, out) for k, c, v in cases]

    if 3 in sections:
        smoke_section(w, h, params, out)
    if 4 in sections:
        tot_min, tot_n, real_n, proc_rows = clean_section(a, rec, params, out)
    else:
        tot_min, tot_n, real_n, proc_rows = 0.0, 0, None, []
    out.append("")
    ok_lat = all(r["ok"] for r in lat_rows)
    out.append(f"summary: latency targets met in {sum(r['ok'] for r in lat_rows)}/{len(lat_rows)} cases"
               f"{'' if ok_lat else ' (NOT all)'}; closed-loop runs ok "
               f"{sum(bool(r.get('ok')) for r in full_rows)}/{len(full_rows)}; false withdrawals {tot_n} in "
               f"{tot_min:.1f} min of clean simulated views (target 0 over >= 30 min), {real_n} on the real clip; "
               f"wall {time.time() - t_wall:.0f} s")
    text = "\n".join(out) + "\n"
    if not a.no_write:
        (ROOT / "benchmarks").mkdir(exist_ok=True)
        (ROOT / "benchmarks" / "cleaning.txt").write_text(text)
        (ROOT / "benchmarks" / "cleaning.json").write_text(json.dumps(
            {"latency": lat_rows, "closed_loop": full_rows, "procedures": proc_rows,
             "false_withdrawals": {"sim_minutes": round(tot_min, 2), "sim": tot_n, "real_clip": real_n}},
            indent=1) + "\n")
    return 0


def smoke_section(w, h, params, out):
    out.append("")
    out.append("## 3. mild smoke, still view")
    smoke = SmokeEffect([SmokePuff(t_on=3.0, rise_s=1.0, hold_s=12.0, decay_s=2.0, peak=0.3, subtype="mild",
                                   seed=1)], w, h)
    rf = run_closed_loop(20.0, w, h, "dwell", image_filter=lambda rgb, t, s: smoke.apply(rgb, t), cleaning=params)
    withdrew = bool(np.any(rf.cleaning_state != cl.IDLE))
    out.append(f"mild smoke (peak veil 0.3 from t = 3 s for 15 s): levels seen {sorted(set(rf.quality_level.tolist()))}, "
               f"withdrawal: {'YES (fail)' if withdrew else 'no'}; camera moved "
               f"{1000 * np.ptp(rf.camera_xyz, axis=0).max():.2f} mm")


def clean_section(a, rec, params, out):
    out.append("")
    out.append("## 4. false withdrawals on clean views (replay: monitor + supervisor trigger; every withdrawal listed)")
    tot_min, tot_n = 0.0, 0
    for view, (frames, times) in rec.items():
        m, n = false_withdrawals_frames(f"sim {view} view, clean (recorded above)", frames, times, params, out)
        tot_min += m
        tot_n += n
    proc_rows = []
    if a.procedures:
        m, n, bags, proc_rows = false_withdrawals_procedures(a.procedures, params, out)
        out.append(f"simulated procedures: {bags} bags, {m:.1f} min outside contamination intervals, "
                   f"{n} false withdrawals")
        tot_min += m
        tot_n += n
    out.append(f"simulated clean views in all: {tot_min:.1f} min, {tot_n} false withdrawals (target 0 over >= 30 min)")
    real_n = None
    if REALCLIP.exists():
        from offline.video import read_rgb_frames

        frames, fps = read_rgb_frames(REALCLIP)
        fps = 1000.0 / 30.0
        times = np.arange(len(frames)) / fps
        _, real_n = false_withdrawals_frames(f"real clip {REALCLIP.name}", frames, times, params, out,
                                             f" at {fps:.1f} fps")
    else:
        out.append(f"real clip not found at {REALCLIP}")

    return tot_min, tot_n, real_n, proc_rows


if __name__ == "__main__":
    sys.exit(main())
