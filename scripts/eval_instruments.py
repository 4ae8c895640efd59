#!/usr/bin/env python3
"""Two instruments with identities on simulated procedures: the tip tracker's candidates through
InstrumentTracker (lapcam_nodes/core/instruments.py), scored against the procedures' truth.

    python scripts/eval_instruments.py DIR [--out benchmarks/instruments.txt] [--no-write]

DIR holds procedure folders (scripts/generate_procedures.py: a bag plus truth.json, whose
per-frame primary_uv / secondary_uv say where both tips project and whether they are in view).
The truth is used for scoring only. Per frame, the reported visible instruments are matched to
the truth tips in view by the assignment of least total distance within --match-px; from that:
- detection: share of frames with a truth tip in view where a reported instrument matches it;
- tip error p50 / p90 (px at the recording's resolution) of the matched pairs, per instrument;
- identity switches: an id whose matched truth instrument changes (primary <-> secondary)
  from its previous match; per minute of video;
- false instruments: reported visible instruments that match no truth tip, per minute.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import itertools
import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


class _Score:
    """Matches one reporter's visible instruments to the truth tips, frame by frame."""

    def __init__(self, match_px: float):
        self.match_px = match_px
        self.seen, self.found = np.zeros(2, int), np.zeros(2, int)
        self.errs: list[list[float]] = [[], []]
        self.last_match: dict[str, int] = {}
        self.switches = self.false = 0

    def add(self, out: list, truths: list[int], tips: list[np.ndarray]) -> None:
        for j in truths:
            self.seen[j] += 1
        best, best_cost = (), math.inf
        for m in range(min(len(out), len(truths)), 0, -1):
            for oi in itertools.permutations(range(len(out)), m):
                for tj in itertools.combinations(truths, m):
                    d = [math.hypot(out[a].u - tips[b][0], out[a].v - tips[b][1]) for a, b in zip(oi, tj)]
                    if max(d) <= self.match_px and sum(d) < best_cost:
                        best, best_cost = tuple(zip(oi, tj, d)), sum(d)
            if best:
                break
        for a, b, d in best:
            self.found[b] += 1
            self.errs[b].append(d)
            ident = out[a].id
            if ident in self.last_match and self.last_match[ident] != b:
                self.switches += 1
            self.last_match[ident] = b
        self.false += len(out) - len(best)


def score(proc: Path, match_px: float) -> dict:
    import cv2

    from lapcam_nodes.core.instruments import InstrumentTracker
    from lapcam_nodes.core.tool_tracker import ToolTipTracker
    from offline.events.params import EventParams
    from offline.events.parse import iter_bag_frames

    cv2.setNumThreads(1)
    doc = json.loads((proc / "truth.json").read_text())
    truth = doc["frames"]
    tt = np.asarray(truth["t"], float)
    tips = [np.asarray(truth["primary_uv"], float), np.asarray(truth["secondary_uv"], float)]
    inview = [np.asarray(truth["primary_in_view"], bool), np.asarray(truth["secondary_in_view"], bool)]
    p = EventParams()
    tracker, inst = ToolTipTracker(p.signals.tracker), InstrumentTracker()
    n = 0
    after, before = _Score(match_px), _Score(match_px)
    for t, rgb in iter_bag_frames(proc, p):
        det = tracker.update(rgb, t)
        det.id = "tracked"
        out = [i for i in inst.update(t, tracker.last_candidates, rgb.shape[1]) if i.visible]
        k = int(np.clip(np.searchsorted(tt, t - 1e-6), 0, len(tt) - 1))
        if k > 0 and abs(tt[k - 1] - t) < abs(tt[k] - t):
            k -= 1
        n += 1
        truths = [j for j in (0, 1) if inview[j][k]]
        at = [tips[0][k], tips[1][k]]
        after.add(out, truths, at)
        before.add([det] if det.visible else [], truths, at)
    minutes = n / float(doc["fps"]) / 60.0
    return {name: dict(minutes=minutes, seen=s.seen, found=s.found, errs=s.errs, switches=s.switches,
                       false=s.false) for name, s in (("before", before), ("after", after))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir", type=Path)
    ap.add_argument("--match-px", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "instruments.txt")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    procs = sorted(d for d in a.dir.iterdir() if (d / "truth.json").is_file())
    if not procs:
        print(f"no procedure folders (with truth.json) under {a.dir}", file=sys.stderr)
        return 2
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    lines = ["lapcam two instruments with identities on simulated procedures (scripts/eval_instruments.py)",
             f"date:     {_dt.datetime.now().astimezone().isoformat(timespec='seconds')}, git {head}, nproc {os.cpu_count()}",
             f"command:  {' '.join(shlex.quote(x) for x in ['python', *sys.argv])}",
             f"match:    a reported tip within {a.match_px:g} px of a truth tip in view (least-total-distance assignment)",
             "",
             "before = the tip tracker's one tracked tool (id 'tracked'); after = InstrumentTracker's left/right",
             "",
             f"{'procedure':<11s} {'code':<7s} {'min':>5s} {'det primary':>12s} {'det second':>11s} "
             f"{'err p50/p90 prim':>17s} {'err p50/p90 sec':>16s} {'switch/min':>10s} {'false/min':>9s}"]
    tot = {c: dict(minutes=0.0, seen=np.zeros(2), found=np.zeros(2), errs=[[], []], switches=0, false=0)
           for c in ("before", "after")}

    def row(name, code, r):
        det = [r["found"][j] / max(r["seen"][j], 1) for j in (0, 1)]
        pe = [np.percentile(r["errs"][j], [50, 90]) if r["errs"][j] else [math.nan] * 2 for j in (0, 1)]
        return (f"{name:<11s} {code:<7s} {r['minutes']:5.1f} {100 * det[0]:11.1f}% {100 * det[1]:10.1f}% "
                f"{pe[0][0]:8.1f}/{pe[0][1]:<8.1f} {pe[1][0]:7.1f}/{pe[1][1]:<8.1f} "
                f"{r['switches'] / r['minutes']:10.2f} {r['false'] / r['minutes']:9.1f}")

    for proc in procs:
        res = score(proc, a.match_px)
        for code, r in res.items():
            lines.append(row(proc.name, code, r))
            print(lines[-1], flush=True)
            t = tot[code]
            for key in ("minutes", "seen", "found", "switches", "false"):
                t[key] += r[key]
            for j in (0, 1):
                t["errs"][j] += r["errs"][j]
    for code, t in tot.items():
        lines.append(row("all", code, t))
    lines.append("")
    lines.append("(det = detection rate on frames with that truth tip in view; err in px at the recording's "
                 "resolution; an identity switch = an id matched to the other truth instrument than before)")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if not a.no_write:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
