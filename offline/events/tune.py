"""Detector threshold tuning on saved signals (tuning procedures only, never held-out).

Signal extraction is fixed; only the detectors' thresholds move.  Each class is
tuned on its own (the detectors are independent, except that visibility ignores
frames inside contamination events, which is tuned first): coordinate descent over
a small grid per parameter, two passes, objective = the class F1 summed over the
tuning bags (ties broken by mean tIoU), starting from the given parameters.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .evaluate import ClassCounts, evaluate_bag, load_truth
from .params import EventParams
from .parse import detect_events, find_bags, load_events
from .signals import Signals

__all__ = ["GRID", "tune_dir", "score", "load_parsed"]

GRID: dict[str, dict[str, list[Any]]] = {
    "contamination": {
        "reaction_s": [0.0, 0.4, 0.8, 1.2, 1.6],
        "retreat_rate": [0.01, 0.02, 0.03, 0.05],
        "dark_rel": [0.25, 0.35, 0.5],
        "link_s": [0.0, 1.0, 3.0, 6.0],
        "require_withdrawal": [True, False],
        "bridge_s": [0.0, 0.4, 1.5],
        "onset_lag_correction": [True, False],
    },
    "visibility": {
        "enter": [0.5, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85],
        "exit": [0.6, 0.7, 0.75, 0.78, 0.82, 0.86, 0.9, 0.95],
        "bridge_s": [0.0, 0.4, 1.0, 2.0],
        "smooth_s": [0.0, 0.2, 0.5, 1.0],
        "ref_window_s": [20.0, 60.0, 120.0, 1e6],
        "exclude_contaminated": [True, False],
        "haze_weight": [0.0, 0.3, 0.5, 0.7],   # <= 0.7: F and C stay in the score
        "after_cleaning_s": [0.0, 2.0, 4.0, 6.0],
        "close_rel": [0.0, 0.5, 0.6, 0.7],
        "close_share": [0.3, 0.5, 0.8],
        "fit_share": [0.0, 0.6, 0.7, 0.8, 0.9],
        "severe": [0.4],
    },
    "depth": {
        "tau_z": [0.03, 0.05, 0.08, 0.1, 0.15, 0.2, 0.3],
        "tau_z_exit": [0.01, 0.02, 0.03, 0.05, 0.08, 0.1],
        "bridge_s": [0.0, 0.3, 0.6, 1.0, 2.0],
        "t_min_s": [0.3, 0.6, 1.0],
        "delta_min_frac": [0.04, 0.08, 0.12],
        "par_slope": [0.5, 1.0, 2.0],
        "par_flow_noise_px": [0.05, 0.1, 0.3],
        "par_rel_floor": [0.02, 0.03, 0.05],
        "par_dz_rel_sd": [0.0, 0.1, 0.2, 0.5],
        "par_dz_slope": [0.05, 0.1, 0.3],
    },
    "interaction": {
        "tau_def": [1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0],
        "tau_def_exit": [0.8, 1.0, 1.2, 1.5, 2.0, 2.5],
        "tau_p": [0.0, 5.0, 10.0, 15.0, 25.0, 40.0],
        "intent_hold_s": [0.0, 0.5, 1.0, 2.0],
        "bridge_s": [0.0, 0.3, 0.5, 1.0, 2.0],
        "energy_min": [0.0, 1.0, 2.0, 4.0, 8.0],
        "t_min_s": [0.6, 1.0, 1.5],
        "nonrigid_weight": [0.0, 2.0, 4.0, 8.0],
        "min_visible_frac": [0.3, 0.5, 0.8],
    },
}


def load_parsed(directory: str | Path, events_dir: str | Path | None = None):
    """[(bag name, Signals, truth, t_offset)] of the parsed bags with a truth sidecar under directory."""
    d = Path(directory)
    ev_dir = Path(events_dir) if events_dir else d / "events"
    data = []
    for b in find_bags(d):
        truth = load_truth(b)
        npz, jp = ev_dir / f"{b.name}.signals.npz", ev_dir / f"{b.name}.events.json"
        if truth is None or not npz.is_file() or not jp.is_file():
            continue
        _, doc = load_events(jp)
        t0 = float(doc["info"].get("t0", 0.0))
        offset = t0 if t0 <= float(truth.get("duration", np.inf)) + 1.0 else 0.0
        data.append((b.name, Signals.load(npz), truth, offset))
    if not data:
        raise FileNotFoundError(f"no parsed bags with truth under {d} (run parse-dir first)")
    return data


def score(data, params: EventParams, cls: str) -> tuple[float, float, ClassCounts]:
    tot = ClassCounts()
    for name, sig, truth, off in data:
        evs = [e for e in detect_events(sig, params) if e.type == cls or cls == "visibility"]
        ev = evaluate_bag(evs, truth, name, t_offset=off)
        tot.add(ev.classes[cls])
    f1 = tot.f1 if np.isfinite(tot.f1) else 0.0
    return f1, (tot.mean_tiou if np.isfinite(tot.mean_tiou) else 0.0), tot


def _valid(section: str, d: dict[str, Any]) -> bool:
    if section == "visibility":
        return d["exit"] >= d["enter"]
    if section == "depth":
        return d["tau_z_exit"] <= d["tau_z"]
    if section == "interaction":
        return d["tau_def_exit"] <= d["tau_def"]
    return True


CLASSES = ("contamination", "visibility", "depth", "interaction")   # the order they are tuned in


def tune_dir(directory: str | Path, events_dir: str | Path | None = None,
             start: EventParams | None = None, passes: int = 2,
             classes: tuple[str, ...] = CLASSES) -> tuple[EventParams, dict[str, Any]]:
    if unknown := set(classes) - set(CLASSES):
        raise ValueError(f"unknown event classes {sorted(unknown)}: choose from {CLASSES}")
    data = load_parsed(directory, events_dir)
    best = start or EventParams()
    report: dict[str, Any] = {}
    for cls in (c for c in CLASSES if c in classes):
        if cls == "interaction" and best.interaction.detector == "learned":
            # the thresholds below belong to the rules; the learned detector is trained (train-detector)
            report[cls] = {"skipped": "interaction.detector is 'learned': train it with train-detector, or "
                                      "tune the rules with {\"interaction\": {\"detector\": \"rules\"}}"}
            continue
        cur = dataclasses.asdict(getattr(best, cls))
        f_best, t_best, _ = score(data, best, cls)
        start_f1 = f_best
        for _ in range(passes):
            improved = False
            for key, values in GRID[cls].items():
                for val in values:
                    if val == cur[key]:
                        continue
                    trial = dict(cur, **{key: val})
                    if not _valid(cls, trial):
                        continue
                    p = best.replace(**{cls: {key: val}})
                    f, ti, _ = score(data, p, cls)
                    if (f, ti) > (f_best + 1e-9, t_best):
                        f_best, t_best, cur, best = f, ti, trial, p
                        improved = True
            if not improved:
                break
        _, _, cc = score(data, best, cls)
        changed = {k: v for k, v in cur.items() if v != dataclasses.asdict(getattr(EventParams(), cls))[k]}
        report[cls] = {"f1": f_best, "f1_start": start_f1, "mean_tiou": t_best, "counts": cc.as_dict(),
                       "changes": changed, "bags": len(data)}
    return best, report
