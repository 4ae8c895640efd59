#!/usr/bin/env python3
"""Generate simulated procedures with the expert camera operator (sim/procedures.py).

Usage:
    nice -n 10 python scripts/generate_procedures.py --out DIR --seeds 0-19 --workers 2
        [--duration 150] [--width 320 --height 240] [--fps 15] [--overwrite] [--ready FILE]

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
from dataclasses import asdict
from multiprocessing import get_context
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse_seeds(text: str) -> list[int]:
    """'0-7,100-119,42' -> [0..7, 100..119, 42] (order kept, duplicates dropped)."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part[1:]:
            a, b = part.split("-", 1) if not part.startswith("-") else (part, part)
            lo, hi = int(a), int(b)
            if hi < lo:
                raise ValueError(f"bad seed range {part!r}")
            out += list(range(lo, hi + 1))
        else:
            out.append(int(part))
    seen: set[int] = set()
    return [s for s in out if not (s in seen or seen.add(s))]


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder (one bag folder per procedure)")
    ap.add_argument("--seeds", default="0-7", help="seeds, e.g. 0-7 or 100-119,5")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--nice", type=int, default=10, help="niceness of the worker processes")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--ready", help="file to touch when all requested procedures are done")
    a = ap.parse_args(argv)

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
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
