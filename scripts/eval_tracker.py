#!/usr/bin/env python3
"""Evaluate the classical tool-tip tracker (lapcam_nodes/core/tool_tracker.py).

Real footage (always): ../shared/realdata/cholec_smoke_1000f_256px.mp4 (no labels
shipped; docs/tracker/real_labels_every10.csv holds hand labels of every 10th frame)
-> fraction of frames with a detection (stateless detect_tip and the stateful
ToolTipTracker), mean confidence, time per frame at 256x256 and at 640x480,
detection/false-positive counts and tip hits against the hand labels, and
false detections on the 25 tissue-only smoky/clear pairs; writes annotated frames
and a contact sheet.

Simulator (``--sim``): renders scenarios of sim.world.SimWorld ("sweep" by default) with the
camera held still (zero joint velocity) and compares the detected tip with the
ground-truth tip pixel: error p50/p90, detection rate when the tip is in view,
false detections when it is not.

The figures go to docs/tracker/README.md (regenerated on every run; the sim section
is kept from the previous run when ``--sim`` is not given).

    python scripts/eval_tracker.py            # real video only (~1 min)
    python scripts/eval_tracker.py --sim      # plus the simulator, "sweep" (~1 min)
    python scripts/eval_tracker.py --sim --sim-scenario sweep,dissect,jumps
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from lapcam_nodes.core.tool_tracker import (
    TipDetection, ToolTipTracker, TrackerParams, detect_candidates, detect_tip)

REALDATA = ROOT.parent / "shared" / "realdata"
VIDEO = REALDATA / "cholec_smoke_1000f_256px.mp4"
OUT = ROOT / "docs" / "tracker"
LABELS = OUT / "real_labels_every10.csv"
ANNOTATE_FRAMES = (0, 100, 148, 233, 255, 340, 870, 970)
# The video's continuous segments (hard cuts from ../shared/realdata/README.md) and
# what they show (by eye).
SEGMENTS = (
    (0, 17, "two instruments (grey grasper, curved metal hook), clear"),
    (18, 36, "no instrument"),
    (37, 64, "chrome instrument mirroring the tissue; blurred grey one in a corner"),
    (65, 85, "only a blurred grey instrument sliver in the top-left corner"),
    (86, 124, "dark shaft lit red by warm light, metal hook tip"),
    (125, 187, "grey shaft from the right, light smoke"),
    (188, 194, "grey shaft, smoke"),
    (195, 227, "grey shaft, heavy haze"),
    (228, 302, "grey shaft in haze, pale gallbladder beside it"),
    (303, 478, "grey shaft plus a second grasper from the left"),
    (479, 790, "grey shaft, smoky"),
    (791, 907, "no main instrument; part of a grey one at the top-left edge"),
    (908, 942, "no instrument"),
    (943, 981, "grey shaft"),
    (982, 987, "no instrument (blurred)"),
    (988, 999, "two instruments over yellow fat"),
)
TIP_TOL_PX = 20.0          # label tolerance at 256 px: labels are eyeballed (+-8 px) and
                           # a blunt shaft end is ~25 px wide, so "on the tip" = within 20 px


# ------------------------------------------------------------------ helpers
def read_video(path: Path) -> tuple[list[np.ndarray], float]:
    from offline.video import read_rgb_frames

    try:
        return read_rgb_frames(path)
    except ValueError as e:
        raise SystemExit(str(e)) from None


def read_labels(path: Path) -> dict[int, tuple[int, list[tuple[float, float]]]]:
    out = {}
    for line in path.read_text().splitlines():
        if not line or line.startswith("#") or line.startswith("frame"):
            continue
        f, pres, tips = (line.split(",") + ["", ""])[:3]
        out[int(f)] = (int(pres), [tuple(map(float, t.split(":"))) for t in tips.split(";") if t])
    return out


def time_per_frame(frames: list[np.ndarray], params: TrackerParams, reps: int = 5
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(wall ms, CPU ms) per frame, each the best of ``reps`` runs.

    Why two: the machine is shared, so wall time includes waiting for a core; the
    CPU time of the calling thread (OpenCV held to one thread while timing, so all
    the work is in it) is what the tracker itself costs.
    """
    n_threads = cv2.getNumThreads()
    wall, cpu = [], []
    try:
        cv2.setNumThreads(1)
        for f in frames:
            bw = bc = 1e9
            for _ in range(reps):
                t0, c0 = time.perf_counter(), time.thread_time()
                detect_tip(f, params)
                bw = min(bw, time.perf_counter() - t0)
                bc = min(bc, time.thread_time() - c0)
            wall.append(bw * 1e3)
            cpu.append(bc * 1e3)
    finally:
        cv2.setNumThreads(n_threads)
    return np.asarray(wall), np.asarray(cpu)


def annotate(rgb: np.ndarray, cands: list[TipDetection], text: str = "",
             truth_uv: tuple[float, float] | None = None) -> np.ndarray:
    """BGR image with the mask outline and tip of every candidate (green: visible)."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    s = max(1, round(512 / max(img.shape[:2])))
    if s > 1:
        img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
    for d in cands[::-1]:
        col = (0, 230, 0) if d.visible else (0, 0, 230)
        if d.contour is not None:
            cv2.polylines(img, [np.round(d.contour * s).astype(np.int32)], True, col, 1, cv2.LINE_AA)
        c = (int(round(d.u * s)), int(round(d.v * s)))
        cv2.circle(img, c, 7, col, 2, cv2.LINE_AA)
        cv2.drawMarker(img, c, col, cv2.MARKER_CROSS, 8, 1)
        cv2.putText(img, f"{d.confidence:.2f}", (c[0] + 9, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, col, 1, cv2.LINE_AA)
    if truth_uv is not None:
        cv2.drawMarker(img, (int(truth_uv[0] * s), int(truth_uv[1] * s)), (255, 255, 0),
                       cv2.MARKER_TILTED_CROSS, 14, 2)
    if text:
        cv2.putText(img, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_jpeg(path: Path, img: np.ndarray, max_bytes: int = 100_000) -> None:
    """JPEG at the best quality that stays under ``max_bytes`` (shrinks if it must)."""
    while True:
        for q in (85, 75, 65, 55, 45):
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, q])
            if ok and len(buf) < max_bytes:
                path.write_bytes(buf.tobytes())
                return
        img = cv2.resize(img, None, fx=0.8, fy=0.8, interpolation=cv2.INTER_AREA)


# ------------------------------------------------------------------ real video
def eval_real(params: TrackerParams, out: Path) -> dict:
    frames, fps = read_video(VIDEO)
    n = len(frames)
    dets = [detect_tip(f, params) for f in frames]
    vis = np.array([d.visible for d in dets])
    conf = np.array([d.confidence for d in dets])
    inside = all(0 <= d.u <= f.shape[1] - 1 and 0 <= d.v <= f.shape[0] - 1
                 for d, f in zip(dets, frames) if d.visible)

    trk = ToolTipTracker(params)
    tv = np.array([trk.update(f, i / fps).visible for i, f in enumerate(frames)])

    load0 = os.getloadavg()[0]
    ms256, cpu256 = time_per_frame(frames[::4], params)
    big = [cv2.resize(f, (640, 480), interpolation=cv2.INTER_LINEAR) for f in frames[::10]]
    ms640, cpu640 = time_per_frame(big, params)
    load1 = os.getloadavg()[0]

    segs = [dict(first=a, last=b, what=w, detected=float(vis[a:b + 1].mean()))
            for a, b, w in SEGMENTS if b < n]
    annotated = {str(f): bool(vis[f]) for f in ANNOTATE_FRAMES if f < n}
    res: dict = dict(
        frames=n, fps=fps, detected_fraction=float(vis.mean()), segments=segs, annotated=annotated,
        mean_confidence_detected=float(conf[vis].mean()) if vis.any() else float("nan"),
        tracker_visible_fraction=float(tv.mean()), detections_inside_image=bool(inside),
        ms_256_median=float(np.median(ms256)), ms_256_p95=float(np.percentile(ms256, 95)),
        ms_640x480_median=float(np.median(ms640)), ms_640x480_p95=float(np.percentile(ms640, 95)),
        cpu_ms_256_median=float(np.median(cpu256)), cpu_ms_256_p95=float(np.percentile(cpu256, 95)),
        cpu_ms_640x480_median=float(np.median(cpu640)),
        cpu_ms_640x480_p95=float(np.percentile(cpu640, 95)),
        load_average_during_timing=float(max(load0, load1)),
    )

    if LABELS.exists():
        lab = read_labels(LABELS)
        tp = fn = fp = tn = hit = 0
        errs = []
        for f, (pres, tips) in sorted(lab.items()):
            d = dets[f]
            if pres == 1:
                if d.visible:
                    tp += 1
                    if tips:
                        e = min(np.hypot(d.u - u, d.v - v) for u, v in tips)
                        errs.append(e)
                        hit += e <= TIP_TOL_PX
                else:
                    fn += 1
            elif pres == 0:
                fp += int(d.visible)
                tn += int(not d.visible)
        res.update(labelled_present=tp + fn, labelled_detected=tp, labelled_absent=fp + tn,
                   labelled_false_positives=fp, labelled_tip_checked=len(errs),
                   labelled_tip_hits=int(hit),
                   labelled_tip_err_median=float(np.median(errs)) if errs else float("nan"))

    # smoky/clear pairs: the same tissue view (no instrument in it) with and without
    # smoke; any detection there is a false positive
    sp = REALDATA / "smoke_pairs"
    if sp.exists():
        n_pairs = det_clear = det_smoky = 0
        for k in range(1, 26):
            a, b = sp / "clear" / f"{k}.jpg", sp / "smoky" / f"{k}.jpg"
            if not (a.exists() and b.exists()):
                continue
            n_pairs += 1
            det_clear += detect_tip(cv2.cvtColor(cv2.imread(str(a)), cv2.COLOR_BGR2RGB), params).visible
            det_smoky += detect_tip(cv2.cvtColor(cv2.imread(str(b)), cv2.COLOR_BGR2RGB), params).visible
        res.update(smoke_pairs=n_pairs, smoke_pairs_detections_clear=int(det_clear),
                   smoke_pairs_detections_smoky=int(det_smoky))

    # annotated frames and a contact sheet
    out.mkdir(parents=True, exist_ok=True)
    for f in ANNOTATE_FRAMES:
        if f < n:
            img = annotate(frames[f], detect_candidates(frames[f], params), f"real frame {f}")
            write_jpeg(out / f"real_{f:04d}.jpg", img)
    tiles = []
    for f in np.linspace(0, n - 1, 48).astype(int):
        img = annotate(frames[f], detect_candidates(frames[f], params), str(f))
        tiles.append(cv2.resize(img, (128, 128), interpolation=cv2.INTER_AREA))
    sheet = np.vstack([np.hstack(tiles[r * 8:(r + 1) * 8]) for r in range(6)])
    write_jpeg(out / "contact_sheet_real.jpg", sheet)
    return res


# ------------------------------------------------------------------ simulator
def eval_sim(params: TrackerParams, out: Path, n_frames: int, scenario: str) -> dict:
    from sim.world import SimWorld, WorldConfig

    cfg = WorldConfig.from_yaml(ROOT / "config" / "robot.yaml", ROOT / "config" / "camera.yaml",
                                scenario=scenario)
    world = SimWorld(cfg)
    dt = 1.0 / 30.0
    try:
        duration = float(world.scenario.duration)
        stride = max(1, int(duration / dt) // n_frames)
        errs, det_in, det_out, ms = [], [], [], []
        examples = []
        q0 = np.zeros(7)
        for k in range(n_frames):
            for _ in range(stride):
                world.step(dt, q0)
            rgb = world.render()
            tr = world.truth()
            t0 = time.perf_counter()
            d = detect_tip(rgb, params)
            ms.append((time.perf_counter() - t0) * 1e3)
            if tr.tip_in_view:
                det_in.append(d.visible)
                if d.visible:
                    errs.append(float(np.hypot(d.u - tr.tip_uv[0], d.v - tr.tip_uv[1])))
            else:
                det_out.append(d.visible)
            if k in (n_frames // 5, n_frames // 2, (4 * n_frames) // 5):
                examples.append((k, rgb, tr))
    finally:
        world.close()
    for k, rgb, tr in examples:
        img = annotate(rgb, detect_candidates(rgb, params), f"sim {scenario} t={tr.t:.1f}s",
                       tuple(tr.tip_uv) if tr.tip_in_view else None)
        write_jpeg(out / f"sim_{scenario}_{k:04d}.jpg", img)
    errs_a = np.asarray(errs)
    return dict(
        scenario=scenario, frames=n_frames, stride_steps=stride,
        frames_tip_in_view=len(det_in), frames_tip_out_of_view=len(det_out),
        detection_rate_in_view=float(np.mean(det_in)) if det_in else float("nan"),
        false_detection_rate_out_of_view=float(np.mean(det_out)) if det_out else float("nan"),
        err_px_p50=float(np.percentile(errs_a, 50)) if errs else float("nan"),
        err_px_p90=float(np.percentile(errs_a, 90)) if errs else float("nan"),
        err_px_max=float(errs_a.max()) if errs else float("nan"),
        ms_640x480_median=float(np.median(ms)), image=f"{cfg.camera.width}x{cfg.camera.height}",
    )


# ------------------------------------------------------------------ README
def write_readme(out: Path, real: dict, sim: list[dict] | None) -> None:
    r = real
    lines = [
        "# Tool-tip tracker: measured figures",
        "",
        "Generated by `python scripts/eval_tracker.py [--sim]` (do not edit by hand; the",
        "raw numbers are in `figures.json`). Tracker: `lapcam_nodes/core/tool_tracker.py`",
        "with default `TrackerParams`.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, shared with other work (load",
        f"average {r['load_average_during_timing']:.1f} while timing). Times: best of 5 runs per",
        "frame, then median / p95 over frames; CPU time = the calling thread's CPU time",
        "with OpenCV held to one thread (what the tracker costs), wall time = elapsed",
        "(includes waiting for a core on this busy machine).",
        "",
        "## Real laparoscopic video",
        "",
        f"`../shared/realdata/cholec_smoke_1000f_256px.mp4`, {r['frames']} frames, 256x256.",
        "",
        "| figure | value |",
        "|---|---|",
        f"| frames with a detection (stateless `detect_tip`) | {r['detected_fraction']:.3f} |",
        f"| frames reported visible by `ToolTipTracker` (t = i / {r['fps']:.0f} fps) | {r['tracker_visible_fraction']:.3f} |",
        f"| mean confidence of detections | {r['mean_confidence_detected']:.2f} |",
        f"| all detections inside the image | {r['detections_inside_image']} |",
        f"| CPU time per frame, 256x256 (median / p95) | {r['cpu_ms_256_median']:.2f} / {r['cpu_ms_256_p95']:.2f} ms |",
        f"| CPU time per frame, 640x480 (upscaled frames; median / p95) | {r['cpu_ms_640x480_median']:.2f} / {r['cpu_ms_640x480_p95']:.2f} ms |",
        f"| wall time per frame, 256x256 (median / p95) | {r['ms_256_median']:.2f} / {r['ms_256_p95']:.2f} ms |",
        f"| wall time per frame, 640x480 (median / p95) | {r['ms_640x480_median']:.2f} / {r['ms_640x480_p95']:.2f} ms |",
    ]
    if "labelled_present" in r:
        lines += [
            f"| hand-labelled frames with an instrument: detected | {r['labelled_detected']} / {r['labelled_present']} |",
            f"| hand-labelled frames without one: false detections | {r['labelled_false_positives']} / {r['labelled_absent']} |",
            f"| detections within {TIP_TOL_PX:.0f} px of a labelled tip | {r['labelled_tip_hits']} / {r['labelled_tip_checked']} (median distance {r['labelled_tip_err_median']:.1f} px) |",
        ]
    if "smoke_pairs" in r:
        lines += [
            f"| `smoke_pairs/` (tissue only, no instrument): false detections, clear / smoky images | {r['smoke_pairs_detections_clear']} / {r['smoke_pairs']}, {r['smoke_pairs_detections_smoky']} / {r['smoke_pairs']} |",
        ]
    lines += [
        "",
        "Hand labels: `real_labels_every10.csv` (every 10th frame, eyeballed on a 32 px grid,",
        "about +-8 px; frames with only a sliver of an instrument at the field edge are",
        "marked ambiguous and left out). On a blunt shaft end the label and the detector",
        "may pick different corners of the ~25 px wide end face, hence the 20 px tolerance.",
        "",
        "Per continuous segment (stateless detector):",
        "",
        "| frames | what is in view | detected |",
        "|---|---|---|",
    ]
    lines += [f"| {g['first']}-{g['last']} | {g['what']} | {g['detected']:.2f} |" for g in r.get("segments", [])]
    lines += [
        "",
        "Where it fails on this video: chrome instruments that mirror the tissue, a dark",
        "shaft lit red (its colour is the tissue's, only darker), blurred slivers in a",
        "corner, and some hazy frames where the shaft merges with pale tissue beside it",
        "(the merged component fails the shape tests; stricter thresholds and openings",
        "recover most but not all).",
        "",
        "Annotated frames (green: reported candidate with confidence, red: candidate below",
        "`min_confidence`; outline = the segmented component; 870 has no instrument, 100 a",
        "red-lit dark shaft the colour cue misses):",
        ", ".join(f"`real_{f:04d}.jpg` ({'detected' if r.get('annotated', {}).get(str(f)) else 'none'})"
                  for f in ANNOTATE_FRAMES) + ";",
        "contact sheet of 48 evenly spaced frames: `contact_sheet_real.jpg`.",
        "",
        "## Simulator",
        "",
    ]
    if not sim:
        lines += ["Not run (`--sim`)."]
    else:
        s0 = sim[0]
        lines += [
            f"`sim.world.SimWorld`, camera held still (zero joint velocity), {s0['image']} images,",
            "frames spread over the whole scenario (one every `stride` steps of 1/30 s);",
            "error = distance between the detected tip and `Truth.tip_uv` (the distal end of",
            "the jaws), over the frames where `Truth.tip_in_view` and a detection exist.",
            "",
            "| scenario | frames (stride) | tip in view / out | detection rate in view "
            "| detections while out of view | error p50 / p90 / max | ms per frame (median, 1 run) |",
            "|---|---|---|---|---|---|---|",
        ]
        for s in sim:
            lines.append(
                f"| `{s['scenario']}` | {s['frames']} ({s['stride_steps']}) "
                f"| {s['frames_tip_in_view']} / {s['frames_tip_out_of_view']} "
                f"| {s['detection_rate_in_view']:.3f} | {s['false_detection_rate_out_of_view']:.3f} "
                f"| {s['err_px_p50']:.1f} / {s['err_px_p90']:.1f} / {s['err_px_max']:.1f} px "
                f"| {s['ms_640x480_median']:.2f} |")
        lines += [
            "",
            "Misses in view are mostly frames where only a short stub of the instrument is",
            "in the image (entering or leaving near the edge: not elongated, or its tip",
            "within 8 working px of the border). A detection while the tip is out of view",
            "is not necessarily wrong: the shaft can still be in the image when the jaws",
            "leave it or hide behind tissue.",
            "",
            "Annotated sim frames (cyan tilted cross: ground truth): `sim_*.jpg`.",
        ]
    lines += [
        "",
        "## How it works (short)",
        "",
        "Per pixel, redness rn = (R - B) / (max(R, G, B) + 20): tissue is red/pink/yellow,",
        "instruments grey/black/silver (bluish under smoke). Instrument pixels: rn below",
        "0.35 x the frame's median rn (clipped to [0, 0.12]), not specular, not in the",
        "black field stop (dark regions hugging the image edge; a black shaft reaching",
        "into the image is kept). Opening/closing, thin structures along the field rim",
        "removed, then connected components that touch the border over a short stretch,",
        "are elongated (PCA), reasonably convex, and darker-in-rn than the tissue ring",
        "around them. A component that fails is retried at stricter thresholds and after",
        "larger openings (instruments merge with pale tissue in haze). Tip = centre of",
        "the distal end along the principal axis, away from the border entry. Confidence",
        "= contrast x elongation x area x solidity terms; reported when >= 0.3.",
        "`ToolTipTracker` adds candidate gating, 2-frame acquisition, a 0.15 s hold",
        "and exponential smoothing (tau 0.04 s).",
        "",
        "Limitations: colour-based, so chrome tools reflecting tissue and dark shafts",
        "lit red are missed; one instrument is reported (the most confident, or the one",
        "nearest the track); the tip of a long sharp taper reads up to a third of the",
        "shaft width short of the apex; a shaft crossing the whole image (both ends at",
        "the border) is not reported, its tip is not in view.",
        "",
        "## Reproduce",
        "",
        "```",
        "cd /work/main && . scripts/setup_env.sh",
        "nice -n 10 python scripts/eval_tracker.py --sim --sim-scenario sweep,dissect,jumps",
        "python -m pytest -q tests/test_tool_tracker.py",
        "```",
        "",
    ]
    (out / "README.md").write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim", action="store_true", help="also evaluate on simulator frames")
    ap.add_argument("--sim-frames", type=int, default=300)
    ap.add_argument("--sim-scenario", default="sweep",
                    help="comma-separated scenario names (sim/scenario.py SCENARIOS)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    params = TrackerParams()
    args.out.mkdir(parents=True, exist_ok=True)
    fig_path = args.out / "figures.json"
    old = json.loads(fig_path.read_text()) if fig_path.exists() else {}
    real = eval_real(params, args.out)
    print(json.dumps(real, indent=1))
    sim = old.get("sim")
    if isinstance(sim, dict):
        sim = [sim]
    if args.sim:
        sim = []
        for name in [x.strip() for x in args.sim_scenario.split(",") if x.strip()]:
            sim.append(eval_sim(params, args.out, args.sim_frames, name))
            print(json.dumps(sim[-1], indent=1))
    fig_path.write_text(json.dumps({"real": real, "sim": sim}, indent=1) + "\n")
    write_readme(args.out, real, sim)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
