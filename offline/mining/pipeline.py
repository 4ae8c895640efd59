"""From folders of bags (or of parsed events) to a knowledge base, a saved miner and the dataset.

Inputs: each folder either holds bags (then its parsed events are in
``<folder>/events``, and the bags that have none yet are parsed first with
``offline.events.parallel.parse_dir``: local Dask processes, or the cluster at
``address``) or holds ``*.events.json`` files (no dataset then, unless ``bags_of``
finds the bag next to it).  The dataset's frames are read from the bags one bag at
a time in this process (only the parsing is mapped over Dask; reading the sampled
frames is a decode pass of a few seconds per bag).
"""
from __future__ import annotations

import json
import pickle
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from offline.events.parse import find_bags, iter_bag_frames

from .dataset import write_dataset
from .features import find_event_files, load_event_files
from .knowledge_base import git_commit, kb_hash, save_knowledge_base
from .miner import StrategyMiner
from .params import MiningParams

__all__ = ["collect_inputs", "run_pipeline", "read_frames", "load_miner"]


def collect_inputs(inputs: Sequence[str | Path], parse_workers: int = 1, address: str | None = None,
                   progress: bool = True, say: Callable[[str], None] = print) -> tuple[list[Path], dict[str, Path]]:
    """Events files of every input, parsing bags without events first; and bag path per procedure."""
    files: list[Path] = []
    bags: dict[str, Path] = {}
    for inp in inputs:
        d = Path(inp)
        found = find_bags(d) if d.is_dir() else []
        if found:
            ev_dir = d / "events"
            missing = [b for b in found if not (ev_dir / f"{Path(b).name}.events.json").is_file()]
            if missing:
                from offline.events.parallel import parse_dir

                say(f"parsing {len(missing)} bag(s) of {d} into {ev_dir}")
                s = parse_dir(d, ev_dir, workers=parse_workers, address=address, progress=progress,
                              skip_existing=True, bags=missing)
                for r in s["failed"]:
                    say(f"warning: {r['name']}: {r['error']}")
            for b in found:
                bags[Path(b).name] = Path(b)
            files += [ev_dir / f"{Path(b).name}.events.json" for b in found
                      if (ev_dir / f"{Path(b).name}.events.json").is_file()]
        else:
            fs = find_event_files(d)
            if not fs:
                raise FileNotFoundError(f"{d}: no bags and no *.events.json")
            files += fs
            for f in fs:   # DIR/events/<name>.events.json next to DIR/<name>/
                cand = f.parent.parent / f.name.replace(".events.json", "")
                if cand.is_dir():
                    bags[cand.name] = cand
    return files, bags


def read_frames(bag: str | Path, need: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frames with the given numbers (0 = first image) of a bag, and their times."""
    want = set(int(i) for i in need)
    frames, times = [], []
    t0 = None
    last = int(max(want)) if want else -1
    for i, (t, rgb) in enumerate(iter_bag_frames(bag)):
        if t0 is None:
            t0 = t
        if i in want:
            frames.append(rgb)
            times.append(t - t0)
        if i >= last:
            break
    if len(frames) != len(want):
        raise ValueError(f"{bag}: {len(frames)} of {len(want)} frames found")
    return np.stack(frames), np.array(times)


def _frame_times(events_file: Path, bag: Path | None) -> np.ndarray:
    npz = Path(str(events_file).replace(".events.json", ".signals.npz"))
    if npz.is_file():
        return np.load(npz)["t"]
    t = [tt for tt, _ in iter_bag_frames(bag)]
    return np.asarray(t) - t[0]


def load_miner(path: str | Path) -> StrategyMiner:
    with open(path, "rb") as f:
        return pickle.load(f)


def run_pipeline(inputs: Sequence[str | Path], out: str | Path, params: MiningParams | None = None,
                 parse_workers: int = 1, address: str | None = None, dataset: bool = True,
                 split_fixed: dict[str, str] | None = None, progress: bool = True,
                 say: Callable[[str], None] | None = None) -> dict[str, Any]:
    say = say or (lambda s: print(s, file=sys.stderr, flush=True))
    p = params or MiningParams()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    files, bags = collect_inputs(inputs, parse_workers, address, progress, say)
    table = load_event_files(files)
    if len(table) < p.wsbgc.n_clusters:
        raise ValueError(f"{len(table)} events in {len(files)} file(s): fewer than K = {p.wsbgc.n_clusters}")
    say(f"{len(table)} events from {len(files)} procedure(s)")
    miner = StrategyMiner(p).fit(table, progress=lambda s: say(f"  {s}"))
    prov = {"code_version": git_commit(), "events_files": [str(f) for f in files],
            "bags": {k: str(v) for k, v in sorted(bags.items())}, "params": p.to_dict(),
            "events": len(table), "created_unix": round(time.time(), 1)}
    kb = miner.knowledge_base(table, prov)
    kb["provenance"]["kb_hash"] = kb_hash(kb)
    save_knowledge_base(kb, out / "knowledge_base.json")
    save_knowledge_base(kb, out / "knowledge_base.yaml")
    with open(out / "miner.pkl", "wb") as f:
        pickle.dump(miner, f)
    # per-event assignment, for inspection and for the evaluation
    assign = [{"procedure": table.videos[table.video[i]], "event_id": int(i - np.flatnonzero(table.video == table.video[i])[0]),
               "type": str(table.types[i]), "t_s": float(table.t_s[i]), "t_e": float(table.t_e[i]),
               "cluster": int(miner.labels_[i]), "strategy": kb["strategies"][int(miner.labels_[i])]["name"],
               "direction": [int(a) for a in miner.directions_[i]]} for i in range(len(table))]
    (out / "assignments.json").write_text(json.dumps(assign))
    summary: dict[str, Any] = {"events": len(table), "procedures": len(files), "kb": str(out / "knowledge_base.yaml"),
                               "miner": str(out / "miner.pkl"), "timings": miner.timings_}
    if dataset:
        procs = []
        for v, name in enumerate(table.videos):
            if name not in bags:
                say(f"warning: no bag for {name}: left out of the dataset")
                continue
            idx = np.flatnonzero(table.video == v)
            evs = [{"event_id": int(j), "type": str(table.types[i]), "t_s": float(table.t_s[i]),
                    "t_e": float(table.t_e[i]), "strategy_id": int(miner.labels_[i]),
                    "strategy_name": kb["strategies"][int(miner.labels_[i])]["name"], "d": miner.directions_[i]}
                   for j, i in enumerate(idx)]
            procs.append({"name": name, "bag": str(bags[name]), "events": evs,
                          "frame_t": _frame_times(Path(files[v]), bags[name])})
        from tqdm import tqdm

        bar = tqdm(total=len(procs), desc="dataset frames", unit="bag", disable=not progress)

        def _tick(name: str) -> None:
            bar.set_postfix_str(name)
            bar.update(1)

        meta = write_dataset(out / "dataset", procs, kb, p.dataset, lambda pr, need: read_frames(pr["bag"], need),
                             {"kb_hash": kb["provenance"]["kb_hash"], "code_version": prov["code_version"],
                              "bags": {pr["name"]: pr["bag"] for pr in procs}, "params": p.to_dict()},
                             split_fixed, progress=_tick)
        bar.close()
        summary["dataset"] = str(out / "dataset")
        summary["dataset_counts"] = {s: {k: v for k, v in c.items() if k in ("samples_before", "samples_after")}
                                     for s, c in meta["counts"].items()}
    summary["wall_s"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary
