#!/usr/bin/env python
"""Run the offline event parser on the real laparoscopic video and plot its signals.

Writes docs/events/realdata_signals.png (F, C, V and S_cont over the frames, the
events found shaded, the video's hard cuts as grey lines) and
docs/events/realdata_events.json (the events and a few figures), and prints the
events.  Usage: python scripts/plot_realdata_events.py [--video PATH] [--out-dir DIR]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from offline.events.params import EventParams
from offline.events.parse import parse_video
from offline.events.visibility import visibility_series

COLOURS = {"interaction": "tab:blue", "depth": "tab:orange", "visibility": "tab:green",
           "contamination": "tab:red"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--video", default=str(ROOT.parent / "shared/realdata/cholec_smoke_1000f_256px.mp4"))
    ap.add_argument("--out-dir", default=str(ROOT / "docs/events"))
    a = ap.parse_args()
    cv2.setNumThreads(1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = EventParams()
    t0 = time.perf_counter()
    res = parse_video(a.video, params)
    wall = time.perf_counter() - t0
    sig = res.signals
    fps = res.info["fps"]
    frame = np.round(sig.t * fps).astype(int)
    seg = np.cumsum(sig.cut.astype(int))           # references never span a hard cut
    v = visibility_series(sig.t, sig.focus, sig.contrast, params.visibility, None, sig.saturation, seg)
    cuts = [int(i) for i in np.flatnonzero(sig.cut)]

    fig, axs = plt.subplots(5, 1, figsize=(9, 8.2), sharex=True)
    rows = [(sig.focus, "F (focus)"), (sig.contrast, "C (std/mean)"), (v, "visibility score"),
            (sig.s_cont, "S_cont"), (sig.sdef, "S_def")]
    for ax, (y, lab) in zip(axs, rows):
        ax.plot(frame, y, lw=0.8, color="k")
        ax.set_ylabel(lab, fontsize=8)
        ax.tick_params(labelsize=7)
        for c in cuts:
            ax.axvline(c, color="0.75", lw=0.6, zorder=0)
    axs[2].axhline(params.visibility.enter, color="tab:green", ls=":", lw=0.8)
    axs[2].axhline(params.visibility.exit, color="tab:green", ls="--", lw=0.6)
    axs[3].axhline(params.signals.view_quality.tau_cont, color="tab:red", ls=":", lw=0.8)
    axs[4].axhline(params.interaction.tau_def, color="tab:blue", ls=":", lw=0.8)
    panel = {"visibility": [0, 1, 2], "contamination": [3], "interaction": [4], "depth": [4]}
    for e in res.events:
        for k in panel[e.type]:
            axs[k].axvspan(e.t_s * fps, e.t_e * fps, color=COLOURS[e.type], alpha=0.2, lw=0)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c, alpha=0.3) for c in COLOURS.values()]
    axs[0].legend(handles, list(COLOURS), fontsize=7, ncol=4, loc="upper right")
    axs[-1].set_xlabel(f"frame ({fps:.1f} fps); grey lines: hard cuts detected by the parser", fontsize=8)
    fig.suptitle(f"Event parser signals on {Path(a.video).name}", fontsize=10)
    fig.tight_layout()
    png = out / "realdata_signals.png"
    fig.savefig(png, dpi=72)
    plt.close(fig)

    evs = [{"type": e.type, "subtype": e.subtype, "t_s": round(e.t_s, 3), "t_e": round(e.t_e, 3),
            "frame_s": int(round(e.t_s * fps)), "frame_e": int(round(e.t_e * fps))} for e in res.events]
    doc = {"video": Path(a.video).name, "frames": sig.n, "fps": fps, "wall_s": round(wall, 2),
           "video_s_per_wall_s": round(res.info["video_s_per_wall_s"], 3),
           "cuts_detected": cuts, "events": evs,
           "F_range": [float(np.min(sig.focus)), float(np.max(sig.focus))],
           "C_range": [float(np.min(sig.contrast)), float(np.max(sig.contrast))],
           "S_cont_max": float(np.max(sig.s_cont))}
    (out / "realdata_events.json").write_text(json.dumps(doc, indent=1))
    print(f"{png} ({png.stat().st_size / 1024:.0f} KB); {sig.n} frames in {wall:.1f} s")
    print(f"hard cuts found after frames: {[c - 1 for c in cuts]}")
    for e in evs:
        print(f"  {e['type']:<14}{e['subtype']:<13} frames {e['frame_s']:4d}-{e['frame_e']:4d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
