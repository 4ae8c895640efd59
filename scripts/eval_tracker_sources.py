#!/usr/bin/env python3
"""The tool tracker on real footage of several shapes: per source, how often it finds the
instrument, how far from the labelled tip, how often it sees one that is not there, how fast.

Sources (read in place from LAPCAM_REALDATA, default ../shared/realdata):
  clip                the shared 256x256 cholecystectomy clip, every 10th frame, hand labels
                      (docs/tracker/real_labels_every10.csv; ambiguous frames left out)
  clip 16:9 / 4:3 @H  the same frames scaled into black bars of another aspect ratio (how a
                      scope tower records a 5:4 picture); labels moved with the picture
  endoscapes          10 real 854x480 frames with per-pixel masks (class 6 = tool); the label
                      tip of each tool region is its pixel farthest from where it enters the view
Tip error is measured at the source's resolution to the nearest labelled tip of the frame.

    python scripts/eval_tracker_sources.py [--out benchmarks/tracker_sources.txt] [--label after]
    PYTHONPATH=OLD_CHECKOUT python scripts/eval_tracker_sources.py --no-write --json old.json   # before
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np

from lapcam_nodes.core.tool_tracker import detect_tip
from offline.video import in_bars, read_rgb_frames

ROOT = Path(__file__).resolve().parents[1]
REALDATA = Path(os.environ.get("LAPCAM_REALDATA", ROOT.parent / "shared" / "realdata"))
LABELS = ROOT / "docs" / "tracker" / "real_labels_every10.csv"
TOOL_CLASS = 6


def clip_labels() -> dict[int, list[tuple[float, float]] | None]:
    """frame -> labelled tips ([] = no instrument); ambiguous frames left out."""
    out: dict[int, list[tuple[float, float]] | None] = {}
    with open(LABELS) as fh:
        for row in csv.DictReader(line for line in fh if not line.startswith("#")):
            present = int(row["present"])
            if present < 0:
                continue
            tips = [tuple(float(x) for x in t.split(":")) for t in row["tips"].split(";") if t]
            out[int(row["frame"])] = tips if present else []
    return out


def mask_tips(tool: np.ndarray) -> list[tuple[float, float]]:
    """Per tool region: the pixel farthest from the region's pixels on the image edge (its entry)."""
    tips = []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(tool.astype(np.uint8), connectivity=8)
    h, w = tool.shape
    for lab in range(1, n):
        if stats[lab, cv2.CC_STAT_AREA] < 0.002 * h * w:
            continue
        ys, xs = np.nonzero(labels == lab)
        edge = (xs <= 2) | (ys <= 2) | (xs >= w - 3) | (ys >= h - 3)
        entry = np.array([xs[edge].mean(), ys[edge].mean()]) if edge.any() else np.array([w / 2, h])
        k = int(np.argmax((xs - entry[0]) ** 2 + (ys - entry[1]) ** 2))
        tips.append((float(xs[k]), float(ys[k])))
    return tips


def sources() -> list[tuple[str, list[tuple[np.ndarray, list | None]]]]:
    frames, _ = read_rgb_frames(REALDATA / "cholec_smoke_1000f_256px.mp4")
    labels = clip_labels()
    clip = [(frames[i], tips) for i, tips in sorted(labels.items()) if i < len(frames)]
    out = [("clip 256x256", clip)]
    for aspect, name, height in ((16 / 9, "16:9", 480), (4 / 3, "4:3", 480), (16 / 9, "16:9", 1080)):
        boxed = []
        for img, tips in clip:
            b, s, x, y = in_bars(img, aspect, height)
            boxed.append((b, [(u * s + x, v * s + y) for u, v in tips]))
        out.append((f"clip in {name} bars @{b.shape[1]}x{b.shape[0]}", boxed))
    endo = []
    for f in sorted((REALDATA / "endoscapes" / "images").glob("*.jpg")):
        m = cv2.imread(str(REALDATA / "endoscapes" / "masks" / f"{f.stem}.png"), cv2.IMREAD_UNCHANGED)
        tool = (m if m.ndim == 2 else m[..., 0]) == TOOL_CLASS
        endo.append((cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB), mask_tips(tool)))
    out.append(("endoscapes 854x480", endo))
    return out


def evaluate(items) -> dict:
    with_tool = [(img, tips) for img, tips in items if tips]
    without = [img for img, tips in items if tips == []]
    errors, found, t0 = [], 0, time.perf_counter()
    for img, tips in with_tool:
        d = detect_tip(img)
        if d.visible:
            found += 1
            errors.append(min(float(np.hypot(d.u - u, d.v - v)) for u, v in tips))
    false = sum(detect_tip(img).visible for img in without)
    n = len(with_tool) + len(without)
    return dict(frames=n, with_tool=len(with_tool), detected=found, without_tool=len(without), false=false,
                err_p50=float(np.percentile(errors, 50)) if errors else None,
                err_p90=float(np.percentile(errors, 90)) if errors else None,
                fps=n / (time.perf_counter() - t0), size=f"{items[0][0].shape[1]}x{items[0][0].shape[0]}")


def table(results: dict[str, dict], label: str) -> list[str]:
    lines = [f"{'source':36s} {'code':>7s} {'detected':>11s} {'tip err p50/p90 px':>19s} {'false':>8s} {'fps':>6s}"]
    for name, r in results.items():
        err = f"{r['err_p50']:.1f} / {r['err_p90']:.1f}" if r["err_p50"] is not None else "-"
        fal = f"{r['false']}/{r['without_tool']}" if r["without_tool"] else "-"
        lines.append(f"{name:36s} {label:>7s} {r['detected']:>4d}/{r['with_tool']:<4d}({100 * r['detected'] / max(r['with_tool'], 1):3.0f}%)"
                     f" {err:>19s} {fal:>8s} {r['fps']:6.1f}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "tracker_sources.txt")
    ap.add_argument("--label", default="now", help="name of this code version in the table")
    ap.add_argument("--before", type=Path, help="a --json of another code version, shown beside")
    ap.add_argument("--before-label", default="before")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    results = {name: evaluate(items) for name, items in sources()}
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    lines = [f"# tool tracker on real footage by source (scripts/eval_tracker_sources.py), "
             f"{dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC, code {commit}, load {os.getloadavg()[0]:.1f}",
             "# detected: frames with a labelled instrument where a tip is reported; tip error at the source's",
             "# resolution to the nearest labelled tip; false: tips reported on frames without an instrument",
             "# (clip labels are eyeballed, about +-8 px at 256 px); fps includes the frames without a tool"]
    if a.before:
        before = json.loads(a.before.read_text())
        for name in results:
            lines += table({name: before[name]}, a.before_label)[1 if name != next(iter(results)) else 0:]
            lines += table({name: results[name]}, a.label)[1:]
    else:
        lines += table(results, a.label)
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if not a.no_write:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
