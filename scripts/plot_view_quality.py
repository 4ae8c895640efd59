#!/usr/bin/env python3
"""Plot F(t), C(t), V(t), levels and S_cont(t) of the view-quality monitor over the
real cholecystectomy video, and print the smoke-pair ranking.

Usage: python scripts/plot_view_quality.py [--realdata ../shared/realdata]
                                           [--out docs/view_quality/view_quality_real_video.png]

Writes the PNG and, beside it, figures.json (the numbers quoted in
docs/view_quality/README.md): smoke-pair ranking, S_cont with and without the
synthetic blob, the visibility under synthetic haze, and the time per frame
(best of 3 runs over 200 frames, at 256x256 and at 640x480).

The blob curve pastes the same synthetic lens splatter as tests/test_view_quality.py
(a fixed opaque reddish disc over 20 % of the image) on frames 500-699 only.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from lapcam_nodes.core import view_quality as vq

ROOT = Path(__file__).resolve().parents[1]
CUTS = [17, 36, 64, 85, 124, 187, 194, 227, 302, 478, 790, 907, 942, 981, 987]


def blob_paster(h: int = 256, w: int = 256, area: float = 0.20, seed: int = 0):
    rng = np.random.default_rng(seed)
    shade = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 20)
    shade /= shade.std()
    yy, xx = np.mgrid[:h, :w]
    r = np.sqrt(area * h * w / np.pi)
    alpha = np.clip((r - np.hypot(xx - 0.62 * w, yy - 0.40 * h)) / 6 + 0.5, 0, 1)[..., None]
    colour = np.array([140, 35, 40], np.float32)[None, None, :] * (1 + 0.1 * shade[..., None])

    def paste(img: np.ndarray) -> np.ndarray:
        col = colour + rng.normal(0, 1.5, img.shape)
        return np.clip(img * (1 - alpha) + col * alpha, 0, 255).astype(np.uint8)
    return paste


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realdata", type=Path, default=ROOT.parent / "shared" / "realdata")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "view_quality" / "view_quality_real_video.png")
    args = ap.parse_args()

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # smoke pairs
    p_bgr = vq.ViewQualityParams(channel_order="bgr")
    rows = []
    for n in range(1, 26):
        s = vq.analyse(cv2.imread(str(args.realdata / "smoke_pairs" / "smoky" / f"{n}.jpg")), p_bgr)
        c = vq.analyse(cv2.imread(str(args.realdata / "smoke_pairs" / "clear" / f"{n}.jpg")), p_bgr)
        rows.append((n, s.focus, c.focus, s.contrast, c.contrast,
                     vq.visibility(s.focus, s.contrast), vq.visibility(c.focus, c.contrast)))
    print("| pair | F smoky | F clear | C smoky | C clear | V smoky / V clear |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n, fs, fc, cs, cc, vs, vc in rows:
        print(f"| {n} | {fs:.4f} | {fc:.4f} | {cs:.3f} | {cc:.3f} | {vs / vc:.3f} |")
    print(f"smoky below clear: V {sum(r[5] < r[6] for r in rows)}/25, "
          f"F {sum(r[1] < r[2] for r in rows)}/25, C {sum(r[3] < r[4] for r in rows)}/25")

    # the video
    from offline.video import read_rgb_frames

    frames, fps = read_rgb_frames(args.realdata / "cholec_smoke_1000f_256px.mp4")
    paste = blob_paster()
    clean, dirty = vq.ViewQualityMonitor(), vq.ViewQualityMonitor()
    sc, sd = [], []
    t0 = time.perf_counter()
    for i, f in enumerate(frames):
        sc.append(clean.update(f, i / fps))
    ms = (time.perf_counter() - t0) / len(frames) * 1e3
    for i, f in enumerate(frames):
        sd.append(dirty.update(paste(f) if 500 <= i < 700 else f, i / fps))
    t = np.arange(len(frames)) / fps
    get = lambda ss, k: np.array([getattr(s, k) for s in ss], float)  # noqa: E731
    F, C, V, S, L = (get(sc, k) for k in ("focus", "contrast", "visibility", "contamination", "level"))
    Sd, Ld = get(sd, "contamination"), get(sd, "level")
    print(f"monitor: {ms:.2f} ms/frame at 256x256; clean video: S_cont max {S.max():.3f}, "
          f"levels (frames) clear/mild/severe/contaminated = {np.bincount(L.astype(int), minlength=4).tolist()}")
    on = np.nonzero(Ld[500:700] == vq.CONTAMINATED)[0]
    print(f"blob frames 500-699: S_cont {Sd[500 + int(0.8 * fps):700].min():.3f}-{Sd[500:700].max():.3f}, "
          f"CONTAMINATED after {on[0] / fps:.2f} s" if len(on) else "blob never flagged")

    figures = {
        "smoke_pairs_smoky_below_clear": {"visibility": int(sum(r[5] < r[6] for r in rows)),
                                          "focus": int(sum(r[1] < r[2] for r in rows)),
                                          "contrast": int(sum(r[3] < r[4] for r in rows)), "pairs": 25},
        "smoke_pairs_v_ratio_min_median_max": [round(float(x), 3) for x in np.percentile(
            [r[5] / r[6] for r in rows], [100, 50, 0])][::-1],
        "clean_video_s_cont_max": round(float(S.max()), 3),
        "clean_video_levels_frames": dict(zip(["clear", "mild", "severe", "contaminated"],
                                              np.bincount(L.astype(int), minlength=4).tolist())),
        "blob_s_cont_min_max": [round(float(Sd[500 + int(0.8 * fps):700].min()), 3),
                                round(float(Sd[500:700].max()), 3)],
        "blob_flagged_after_s": round(float(on[0] / fps), 2) if len(on) else None,
    }
    # visibility under synthetic haze (same stretch of video, fresh monitor, after 30 frames)
    haze = {}
    for a, b in ((303, 403), (600, 700), (791, 891)):
        for h in (200.0, 128.0):
            m = vq.ViewQualityMonitor()
            k = 0
            res = {}
            for alpha in (0.0, 0.3, 0.75):
                vs = []
                for i in range(a, b):
                    img = frames[i] if alpha == 0 else np.clip(
                        (1 - alpha) * frames[i].astype(np.float32) + alpha * h, 0, 255).astype(np.uint8)
                    vs.append(m.update(img, k / fps).visibility)
                    k += 1
                res[str(alpha)] = [round(float(np.nanmin(vs[30:])), 2), round(float(np.nanmax(vs[30:])), 2)]
            haze[f"frames {a}-{b - 1}, haze {h:.0f}"] = res
    figures["haze_visibility_min_max"] = haze
    timing = {}
    for name, seq in (("256x256", frames[300:500]),
                      ("640x480", [cv2.resize(f, (640, 480)) for f in frames[300:500]])):
        best = []
        for _ in range(3):
            m = vq.ViewQualityMonitor()
            t0 = time.perf_counter()
            for i, f in enumerate(seq):
                m.update(f, i / fps)
            best.append((time.perf_counter() - t0) / len(seq) * 1e3)
        timing[name] = round(min(best), 2)
    figures["ms_per_frame_best_of_3"] = timing
    print(json.dumps(figures, indent=1))

    p = vq.ViewQualityParams()
    fig, ax = plt.subplots(4, 1, figsize=(8, 7.2), sharex=True, dpi=80)
    ax[0].plot(t, F, lw=0.8, color="tab:blue")
    ax[0].plot(t, get(sc, "focus_ref"), lw=0.8, ls="--", color="tab:blue", alpha=0.6, label="baseline (p90, 30 s)")
    ax[0].set_ylabel("F (focus)")
    ax[0].legend(loc="upper right", fontsize=7)
    ax[1].plot(t, C, lw=0.8, color="tab:green")
    ax[1].plot(t, get(sc, "contrast_ref"), lw=0.8, ls="--", color="tab:green", alpha=0.6)
    ax[1].set_ylabel("C (std/mean)")
    ax[2].plot(t, V, lw=0.8, color="k", label="V")
    for y, c in ((p.mild_enter, "orange"), (p.severe_enter, "red")):
        ax[2].axhline(y, color=c, lw=0.7, ls=":")
    ax2 = ax[2].twinx()
    ax2.step(t, L, where="post", color="tab:red", lw=0.8, alpha=0.7)
    ax2.set_yticks([0, 1, 2, 3], ["clear", "mild", "severe", "cont."], fontsize=7)
    ax2.set_ylim(-0.2, 3.2)
    ax[2].set_ylabel("V (vs baseline)")
    ax[3].plot(t, S, lw=0.8, color="tab:purple", label="real video")
    ax[3].plot(t, Sd, lw=0.8, color="tab:red", alpha=0.7, label="+ synthetic blob, frames 500-699")
    ax[3].axhline(p.tau_cont, color="k", lw=0.7, ls=":", label="tau_cont = 0.12")
    ax[3].set_ylabel("S_cont")
    ax[3].set_xlabel("time (s), 33.3 fps; grey lines: hard cuts")
    ax[3].legend(loc="upper right", fontsize=7)
    for a in ax:
        for c in CUTS:
            a.axvline((c + 1) / fps, color="0.8", lw=0.5, zorder=0)
    fig.suptitle("View quality over cholec_smoke_1000f_256px.mp4", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KB)")
    (args.out.parent / "figures.json").write_text(json.dumps(figures, indent=1) + "\n")
    return figures


if __name__ == "__main__":
    main()
