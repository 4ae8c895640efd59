"""Supervision dataset (Section III-D): frames at 10 Hz inside the events, (strategy, direction) labels.

On disk (``DIR``):
  index.csv      one row per sample: sample, procedure, split, t (s from the first
                 frame), frame_file (frames/<procedure>.npy), frame_index (row in it),
                 event_id (index of the event in that procedure's events file),
                 event_type, strategy_id, strategy_name, du, dv, dz (in {-1, 0, 1},
                 camera command convention), zero (1 if d = (0, 0, 0)), kept (1: in
                 the balanced set; zero-direction samples downsampled per split)
  frames/<procedure>.npy   N x H x W x 3 uint8 (np.save format: np.load(mmap_mode="r")
                 opens it without reading it; every sampled frame once, shared by the
                 samples that use it)
  dataset.json   provenance (bags, events files, knowledge base hash, parameters,
                 code version) and the counts per split / strategy / direction
``SupervisionDataset`` (torch) reads it; every DataLoader worker memory-maps the
frame files itself on first use, no bag is opened.
"""
from __future__ import annotations

import csv
import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .params import DatasetParams

__all__ = ["INDEX_COLUMNS", "sample_times", "split_procedures", "plan_samples", "balance_zero",
           "write_dataset", "read_index", "SupervisionDataset", "dataset_counts"]

INDEX_COLUMNS = ("sample", "procedure", "split", "t", "frame_file", "frame_index", "event_id", "event_type",
                 "strategy_id", "strategy_name", "du", "dv", "dz", "zero", "kept")


def sample_times(t_s: float, t_e: float, rate_hz: float) -> np.ndarray:
    """t_s, t_s + 1/rate, ... <= t_e (at least one sample per event)."""
    n = int(math.floor((t_e - t_s) * rate_hz + 1e-9)) + 1
    return t_s + np.arange(max(n, 1)) / rate_hz


def split_procedures(names: Sequence[str], fractions: Sequence[float], seed: int = 0,
                     fixed: dict[str, str] | None = None) -> dict[str, str]:
    """Procedure -> train / val / test, by procedure (never by frame); ``fixed`` wins.

    Shuffled with ``seed``; each non-empty fraction gets at least one procedure when
    there are enough of them."""
    fixed = dict(fixed or {})
    free = sorted(n for n in names if n not in fixed)
    rng = np.random.default_rng(seed)
    order = [free[i] for i in rng.permutation(len(free))]
    f = np.asarray(fractions, float)
    f = f / f.sum()
    counts = np.floor(f * len(order)).astype(int)
    for i in range(3):
        if f[i] > 0 and counts[i] == 0 and len(order) - counts.sum() > 0:
            counts[i] += 1
    while counts.sum() < len(order):
        counts[int(np.argmax(f * len(order) - counts))] += 1
    while counts.sum() > len(order):
        counts[int(np.argmax(counts))] -= 1
    out = dict(fixed)
    pos = 0
    for name, c in zip(("train", "val", "test"), counts):
        for n in order[pos:pos + c]:
            out[n] = name
        pos += c
    return out


def plan_samples(procedure: str, frame_t: np.ndarray, events: Iterable[dict[str, Any]], rate_hz: float
                 ) -> tuple[list[dict[str, Any]], np.ndarray]:
    """Samples of one procedure and the frame numbers (into ``frame_t``) they need.

    ``events``: dicts with event_id, type, t_s, t_e, strategy_id, strategy_name, d (3 ints).
    Each sample takes the frame nearest to its time."""
    frame_t = np.asarray(frame_t, float)
    rows = []
    for e in events:
        for t in sample_times(float(e["t_s"]), float(e["t_e"]), rate_hz):
            f = int(np.clip(np.searchsorted(frame_t, t), 0, len(frame_t) - 1))
            if f > 0 and abs(frame_t[f - 1] - t) <= abs(frame_t[f] - t):
                f -= 1
            d = [int(a) for a in e["d"]]
            rows.append({"procedure": procedure, "t": round(float(t), 4), "frame": f, "event_id": int(e["event_id"]),
                         "event_type": e["type"], "strategy_id": int(e["strategy_id"]),
                         "strategy_name": e["strategy_name"], "du": d[0], "dv": d[1], "dz": d[2],
                         "zero": int(d == [0, 0, 0])})
    need = np.unique([r["frame"] for r in rows]).astype(int) if rows else np.zeros(0, int)
    return rows, need


def balance_zero(rows: list[dict[str, Any]], seed: int = 0) -> None:
    """Set ``kept``: per split, zero-direction samples randomly reduced to the non-zero count (paper)."""
    rng = np.random.default_rng(seed)
    by_split: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        r["kept"] = 1
        by_split[r["split"]].append(i)
    for split in sorted(by_split):
        idx = by_split[split]
        zero = [i for i in idx if rows[i]["zero"]]
        nonzero = len(idx) - len(zero)
        if len(zero) > nonzero:
            drop = rng.choice(len(zero), len(zero) - nonzero, replace=False)
            for j in drop:
                rows[zero[int(j)]]["kept"] = 0


def dataset_counts(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Samples per split x strategy and per split x direction class, before and after balancing."""
    out: dict[str, Any] = {}
    for split in sorted({r["split"] for r in rows}):
        rs = [r for r in rows if r["split"] == split]
        kept = [r for r in rs if int(r["kept"])]
        dkey = lambda r: f"{int(r['du'])},{int(r['dv'])},{int(r['dz'])}"  # noqa: E731
        out[split] = {
            "procedures": sorted({r["procedure"] for r in rs}),
            "samples_before": len(rs), "samples_after": len(kept),
            "zero_before": sum(int(r["zero"]) for r in rs), "zero_after": sum(int(r["zero"]) for r in kept),
            "strategy_before": dict(Counter(r["strategy_name"] for r in rs).most_common()),
            "strategy_after": dict(Counter(r["strategy_name"] for r in kept).most_common()),
            "direction_before": dict(Counter(dkey(r) for r in rs).most_common()),
            "direction_after": dict(Counter(dkey(r) for r in kept).most_common()),
            "axis_before": {ax: dict(Counter(int(r[ax]) for r in rs)) for ax in ("du", "dv", "dz")},
            "axis_after": {ax: dict(Counter(int(r[ax]) for r in kept)) for ax in ("du", "dv", "dz")},
        }
    return out


def write_dataset(out_dir: str | Path, procedures: Sequence[dict[str, Any]], kb: dict[str, Any],
                  p: DatasetParams, frames_of: Callable[[dict[str, Any], np.ndarray], tuple[np.ndarray, np.ndarray]],
                  provenance: dict[str, Any], split_fixed: dict[str, str] | None = None,
                  progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Build the dataset.

    ``procedures``: per procedure {name, bag, frame_t (s from the first frame), events:
    [event dicts as plan_samples wants]}.  ``frames_of(proc, frame_numbers)`` returns
    (frames N x H x W x 3 uint8 in that order, their times)."""
    out = Path(out_dir)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    split = split_procedures([pr["name"] for pr in procedures], p.split, p.seed, split_fixed)
    rows: list[dict[str, Any]] = []
    for pr in procedures:
        if progress:
            progress(pr["name"])
        r, need = plan_samples(pr["name"], pr["frame_t"], pr["events"], p.rate_hz)
        if not r:
            continue
        frames, _t = frames_of(pr, need)
        if p.frame_size and p.frame_size[0] > 0:
            import cv2

            frames = np.stack([cv2.resize(f, tuple(p.frame_size), interpolation=cv2.INTER_AREA) for f in frames])
        rel = f"frames/{pr['name']}.npy"
        np.save(out / rel, np.ascontiguousarray(frames, np.uint8))
        pos = {int(f): i for i, f in enumerate(need)}
        for x in r:
            x["split"] = split[pr["name"]]
            x["frame_file"] = rel
            x["frame_index"] = pos[int(x.pop("frame"))]
        rows += r
    for i, x in enumerate(rows):
        x["sample"] = i
    balance_zero(rows, p.seed)
    with open(out / "index.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(INDEX_COLUMNS))
        w.writeheader()
        for x in rows:
            w.writerow({c: x[c] for c in INDEX_COLUMNS})
    counts = dataset_counts(rows)
    meta = {"format": "lapcam-supervision/1", "index": "index.csv", "columns": list(INDEX_COLUMNS),
            "rate_hz": p.rate_hz, "splits": split, "strategies": [
                {"id": s["id"], "name": s["name"], "direction": s.get("direction")} for s in kb["strategies"]],
            "counts": counts, **provenance}
    (out / "dataset.json").write_text(json.dumps(meta, indent=1))
    return meta


def counts_markdown(doc: dict[str, Any]) -> str:
    """The counts of a ``dataset.json`` as markdown tables (per split, before / after the
    zero-direction downsampling): what docs/mining.md shows for a built dataset."""
    c, order = doc["counts"], [s for s in ("train", "val", "test") if s in doc["counts"]]
    L = [f"Dataset `{doc.get('index', 'index.csv')}`: {doc.get('rate_hz', '?')} Hz inside the events, "
         f"kb_hash {doc.get('kb_hash', '?')}, code {doc.get('code_version', '?')}", "",
         "| split | procedures | samples before / after | zero-direction before / after | du -1 / 0 / +1 | "
         "dv -1 / 0 / +1 | dz -1 / 0 / +1 |", "|---|---|---|---|---|---|---|"]
    for sp in order:
        r = c[sp]
        ax = [" / ".join(str(r["axis_after"][a].get(k, 0)) for k in ("-1", "0", "1")) for a in ("du", "dv", "dz")]
        L.append(f"| {sp} | {', '.join(r['procedures'])} | {r['samples_before']} / {r['samples_after']} | "
                 f"{r['zero_before']} / {r['zero_after']} | " + " | ".join(ax) + " |")
    L += ["", "(axis classes after the downsampling)", "",
          "| strategy | " + " | ".join(f"{sp} before / after" for sp in order) + " |",
          "|---|" + "---|" * len(order)]
    names = sorted({k for sp in order for k in c[sp]["strategy_before"]},
                   key=lambda k: -sum(c[sp]["strategy_before"].get(k, 0) for sp in order))
    for nm in names:
        L.append(f"| {nm} | " + " | ".join(f"{c[sp]['strategy_before'].get(nm, 0)} / {c[sp]['strategy_after'].get(nm, 0)}"
                                           for sp in order) + " |")
    return "\n".join(L) + "\n"


def read_index(path: str | Path) -> list[dict[str, Any]]:
    """index.csv rows with numeric columns as numbers (pandas.read_csv reads the same file)."""
    ints = ("sample", "frame_index", "event_id", "strategy_id", "du", "dv", "dz", "zero", "kept")
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            for c in ints:
                r[c] = int(r[c])
            r["t"] = float(r["t"])
            out.append(r)
    return out


class SupervisionDataset:
    """torch Dataset over a dataset folder: (image C x H x W uint8 tensor, strategy id, direction classes).

    Direction classes are d + 1 in {0, 1, 2} per axis (for a 3-way classifier per axis).
    ``split``: "train" | "val" | "test" | None (all); ``kept_only``: the balanced set."""

    def __init__(self, root: str | Path, split: str | None = "train", kept_only: bool = True,
                 transform: Callable | None = None) -> None:
        self.root = Path(root)
        rows = read_index(self.root / "index.csv")
        self.rows = [r for r in rows if (split is None or r["split"] == split) and (not kept_only or r["kept"])]
        self.transform = transform
        self._frames: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.rows)

    def _array(self, rel: str) -> np.ndarray:
        a = self._frames.get(rel)
        if a is None:   # opened lazily, so each DataLoader worker maps its own copy
            a = self._frames[rel] = np.load(self.root / rel, mmap_mode="r")
        return a

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_frames"] = {}
        return d

    def __getitem__(self, i: int):
        import torch

        r = self.rows[i]
        img = torch.from_numpy(np.array(self._array(r["frame_file"])[r["frame_index"]])).permute(2, 0, 1)
        if self.transform is not None:
            img = self.transform(img)
        d = torch.tensor([r["du"] + 1, r["dv"] + 1, r["dz"] + 1], dtype=torch.long)
        return img, int(r["strategy_id"]), d
