#!/usr/bin/env python3
"""Generate simulated procedures with the expert camera operator (sim.procedures).

Usage:
    nice -n 10 python scripts/generate_procedures.py --out DIR --seeds 0-19 --workers 2
        [--duration 150] [--width 320 --height 240] [--fps 15] [--overwrite] [--ready FILE]
    python scripts/generate_procedures.py --examples DIR/proc_0000 docs/procedures
    python scripts/generate_procedures.py --summary DIR [DIR ...] --summary-out docs/procedures/cost.md

One process per procedure (concurrent.futures, spawn), each seed fully deterministic.
Writes DIR/proc_<seed>/ (rosbag2 MCAP folder + truth.json) and DIR/index.json (seeds,
wall time per procedure, event counts). A procedure whose truth.json exists is
skipped unless --overwrite; a half-written one (no truth.json) is regenerated.
``--ready FILE`` touches FILE when every requested procedure is done.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path


def _worker(seed: int, out: str, cfg_kw: dict, niceness: int) -> dict:
    try:
        cur = os.nice(0)
        if niceness > cur:
            os.nice(niceness - cur)
    except OSError:
        pass
    from sim.procedures import ProcedureConfig, run_procedure

    cpu0 = time.process_time()
    res = run_procedure(seed, out, ProcedureConfig(**cfg_kw))
    ev: dict[str, int] = {}
    for e in res.truth["events"]:
        ev[e["type"]] = ev.get(e["type"], 0) + 1
    return {"seed": seed, "bag": res.bag.name, "wall_s": round(res.wall_s, 2),
            "cpu_s": round(time.process_time() - cpu0, 2), "frames": res.frames, "events": ev,
            "primary_in_view": res.truth["summary"]["primary_in_view_when_usable"]}


def pick_example_times(truth: dict) -> dict[str, float]:
    """Frame times that show each situation (clear, smoke, contamination, two instruments, deformation)."""
    import numpy as np

    fr = truth["frames"]
    t = np.array(fr["t"])
    smoke = np.array(fr["smoke_density"])
    cont = np.array(fr["contamination_coverage"])
    fade = np.array(fr["scope_out_fade"])
    in1 = np.array(fr["primary_in_view"])
    in2 = np.array(fr["secondary_in_view"])
    ev = truth["events"]
    busy = np.zeros(len(t), bool)
    for e in ev:
        if e["type"] in ("visibility", "contamination", "interaction"):
            busy |= (t >= e["t_s"] - 1.0) & (t <= e["t_e"] + 1.0)
    quiet = in1 & ~busy & (fade == 0) & (smoke == 0) & (cont == 0)
    if (quiet & ~in2).any():
        quiet &= ~in2
    out: dict[str, float] = {}
    if quiet.any():
        out["clear"] = float(t[np.nonzero(quiet)[0][len(np.nonzero(quiet)[0]) // 2]])
    sev = [e for e in ev if e["type"] == "visibility" and e["subtype"] == "severe"]
    if sev:
        m = (t >= sev[0]["t_s"]) & (t <= sev[0]["t_e"])
        out["smoke"] = float(t[m][np.argmax(smoke[m])])
    con = [e for e in ev if e["type"] == "contamination"]
    if con:
        m = (t >= con[0]["t_s"] + 0.8) & (fade == 0) & (cont > 0)
        if m.any():
            out["contamination"] = float(t[m][0])
    both = in1 & in2 & (smoke == 0) & (cont == 0) & (fade == 0)
    if both.any():
        w, h = truth["resolution"]
        uv1 = np.array([[np.nan] * 2 if p is None else [np.nan if v is None else v for v in p]
                        for p in fr["primary_uv"]], float)
        uv2 = np.array([[np.nan] * 2 if p is None else [np.nan if v is None else v for v in p]
                        for p in fr["secondary_uv"]], float)
        sep = np.linalg.norm(uv1 - uv2, axis=1) / w
        margin = np.minimum(np.minimum(uv1, uv2).min(axis=1) / w,
                            np.minimum(np.array([w, h]) - np.maximum(uv1, uv2), 1e9).min(axis=1) / w)
        score = np.where(both & (sep > 0.15) & (sep < 0.5), margin, -np.inf)
        k = int(np.argmax(score)) if np.isfinite(score).any() else int(np.nonzero(both)[0][0])
        out["two_instruments"] = float(t[k])
    return out


def write_deformation_example(path: Path, width: int = 320, height: int = 240, quality: int = 85) -> str:
    """Undeformed | press (4 mm) | pull (10 mm) crops around the tip, same frame (sim.procedures.apply_deformation)."""
    import cv2
    import numpy as np

    from lapcam_nodes.core.camera import CameraModel
    from sim.procedures import Interaction, apply_deformation
    from sim.world import SimWorld, WorldConfig

    with SimWorld(WorldConfig.from_yaml(camera=CameraModel(width, height), scenario="dwell",
                                        tissue_detail=0.12)) as w:
        img, _, mask = w.render_with_labels()
        tr, T = w.truth(), w.camera_pose_matrix()
        tip = tr.tool_tip_world
        c = np.array([tip[0], tip[1], w.tissue.height(tip[0], tip[1])])
        back = w.port - c
        back[2] = 0.0
        pull_dir = back / np.linalg.norm(back) + np.array([0.0, 0.0, 1.4])
        pull_dir /= np.linalg.norm(pull_dir)
        press = apply_deformation(img, mask, Interaction("press", "press", 0.004, c, np.array([0, 0, -1.0])),
                                   T, w.camera)
        pull = apply_deformation(img, mask, Interaction("pull", "pull", 0.010, c, pull_dir), T, w.camera)
        uv = w.camera.project(T[:3, :3].T @ (c - T[:3, 3]))
    cw, ch = width * 5 // 8, height * 5 // 8
    u0 = int(np.clip(uv[0] - cw / 2, 0, width - cw))
    v0 = int(np.clip(uv[1] - ch / 2, 0, height - ch))
    crops = [im[v0:v0 + ch, u0:u0 + cw] for im in (img, press, pull)]
    sep = np.full((ch, 3, 3), 255, np.uint8)
    strip = np.hstack([crops[0], sep, crops[1], sep, crops[2]])
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), strip[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    return f"{path.name} (undeformed | press 4 mm | pull 10 mm, {path.stat().st_size // 1024} KB)"


def write_examples(bag: Path, out_dir: Path, quality: int = 85) -> dict[str, str]:
    """JPEG frames of one generated procedure for the docs (each well under 60 KB at 320 x 240)."""
    import cv2

    from lapcam_nodes.image_codec import image_to_rgb
    from lapcam_nodes.bag import BagReader

    truth = json.loads((bag / "truth.json").read_text())
    times = pick_example_times(truth)
    out_dir.mkdir(parents=True, exist_ok=True)
    want = {name: int(round(t * 1e9)) for name, t in times.items()}
    got: dict[str, str] = {}
    with BagReader(bag) as r:
        for name, t_ns in want.items():
            for _, _, t, msg in r.decoded(topics=["/camera/image_raw"], start_ns=t_ns, end_ns=t_ns + 100_000_000):
                path = out_dir / f"{name}.jpg"
                cv2.imwrite(str(path), image_to_rgb(msg)[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
                got[name] = f"{path.name} (t = {t / 1e9:.2f} s, {path.stat().st_size // 1024} KB)"
                break
    got["deformation"] = write_deformation_example(out_dir / "deformation.jpg", *truth["resolution"], quality)
    return got


def summary_markdown(dirs: list[Path]) -> str:
    """What generating each set cost and what it holds, from its index.json (the figures of
    docs/procedures/cost.md)."""
    import datetime as _dt

    import numpy as np

    lines = ["<!-- written by scripts/generate_procedures.py --summary -->",
             f"Written {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC from each set's `index.json` "
             f"(per procedure: CPU and wall seconds of its worker process, as the generator measured them).", "",
             "| set | seeds | duration, size, fps | CPU s per procedure (min / mean / max) | CPU s per simulated s "
             "| wall s (min / max) | bag MB per procedure (mean) | events per procedure (mean) | primary tool in view |",
             "|---|---|---|---|---|---|---|---|---|"]
    for d in dirs:
        idx = json.loads((d / "index.json").read_text())
        cfg, procs = idx.get("config", {}), [p for p in idx["procedures"].values() if "error" not in p]
        if not procs:
            lines.append(f"| {d.name} | none complete | | | | | | | |")
            continue
        cpu = np.array([p["cpu_s"] for p in procs])
        wall = np.array([p["wall_s"] for p in procs])
        kinds = sorted({k for p in procs for k in p["events"]})
        ev = ", ".join(f"{k} {np.mean([p['events'].get(k, 0) for p in procs]):.1f}" for k in kinds)
        seeds = sorted(int(p["seed"]) for p in procs)
        mb = np.mean([sum(f.stat().st_size for f in (d / p["bag"]).glob("*.mcap"))
                      for p in procs if (d / p["bag"]).is_dir()] or [np.nan]) / 1e6
        dur = float(cfg.get("duration", np.nan))
        lines.append(f"| {d.name} | {', '.join(map(str, seeds))} | {dur:.0f} s, "
                     f"{cfg.get('width')}x{cfg.get('height')}, {float(cfg.get('fps', np.nan)):.0f} | "
                     f"{cpu.min():.0f} / {cpu.mean():.0f} / {cpu.max():.0f} | "
                     f"{cpu.mean() / dur:.2f} | {wall.min():.0f} / {wall.max():.0f} | {mb:.0f} | "
                     f"{ev} | {np.mean([p['primary_in_view'] for p in procs]):.3f} |")
    lines += ["", "Wall time depends on what else the machine runs (workers in parallel, other jobs); "
              "CPU time is the figure to plan with."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="output folder (one bag folder per procedure)")
    ap.add_argument("--seeds", default="0-7", help="seeds, e.g. 0-7 or 100-119,5")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--nice", type=int, default=10, help="niceness of the worker processes")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--ready", help="file to touch when all requested procedures are done")
    ap.add_argument("--examples", nargs=2, metavar=("BAG", "OUT_DIR"),
                    help="only write example JPEG frames of a generated procedure (docs/procedures/)")
    ap.add_argument("--summary", nargs="+", type=Path, metavar="DIR",
                    help="only summarise generated sets (their index.json) as a markdown table")
    ap.add_argument("--summary-out", type=Path, help="write the --summary table here (default: print it)")
    a = ap.parse_args(argv)
    if a.summary:
        text = summary_markdown(a.summary)
        if a.summary_out:
            a.summary_out.parent.mkdir(parents=True, exist_ok=True)
            a.summary_out.write_text(text)
        print(text, end="")
        return 0
    if a.examples:
        for name, what in write_examples(Path(a.examples[0]), Path(a.examples[1])).items():
            print(f"{name}: {what}")
        return 0

    if not a.out:
        ap.error("--out is required")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from offline.provenance import parse_seeds

    seeds = parse_seeds(a.seeds)
    cfg_kw = {"duration": a.duration, "width": a.width, "height": a.height, "fps": a.fps}
    todo = []
    for s in seeds:
        d = out / f"proc_{s:04d}"
        if d.exists() and (d / "truth.json").exists() and not a.overwrite:
            print(f"seed {s}: done already ({d})", flush=True)
            continue
        if d.exists():
            shutil.rmtree(d)
        todo.append(s)
    t0 = time.time()
    results = []
    if todo:
        with ProcessPoolExecutor(max_workers=max(1, a.workers), mp_context=get_context("spawn")) as ex:
            futs = {ex.submit(_worker, s, str(out), cfg_kw, a.nice): s for s in todo}
            for f in as_completed(futs):
                s = futs[f]
                try:
                    r = f.result()
                except Exception as exc:  # keep going; report at the end
                    print(f"seed {s}: FAILED: {exc!r}", flush=True)
                    results.append({"seed": s, "error": repr(exc)})
                    continue
                results.append(r)
                print(f"seed {s}: {r['frames']} frames, wall {r['wall_s']:.0f} s, cpu {r['cpu_s']:.0f} s, "
                      f"events {r['events']}, tool in view {r['primary_in_view']:.3f}", flush=True)
    idx_path = out / "index.json"
    index = json.loads(idx_path.read_text()) if idx_path.exists() else {"procedures": {}}
    index["config"] = cfg_kw
    for r in results:
        index["procedures"][str(r["seed"])] = r
    idx_path.write_text(json.dumps(index, indent=1, sort_keys=True))
    failed = [r for r in results if "error" in r]
    print(f"{len(todo) - len(failed)}/{len(todo)} generated in {time.time() - t0:.0f} s wall "
          f"({a.workers} workers) -> {out}", flush=True)
    if a.ready and not failed:
        Path(a.ready).touch()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
