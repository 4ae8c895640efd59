"""Reference strategy labels of detected events, from the simulator's truth sidecars (evaluation only).

A detected event takes the ``response`` of the truth event of the same type it
matches (greedy one-to-one, tIoU >= 0.5: offline.events.evaluate.match_intervals).
Fallback for an unmatched event: the same response rule as the sidecar's
(sim.procedures.event_responses, re-stated here because offline/ never imports
sim/; a test keeps the two equal) applied to the detected interval and type over
the sidecar's strategy intervals.  truth.json is read as a JSON file, nothing else.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from offline.events.evaluate import match_intervals

__all__ = ["response_for_interval", "reference_labels", "load_truth_file", "RESPONSE_MIN_SHARE"]

RESPONSE_MIN_SHARE = 0.3


def response_for_interval(kind: str, subtype: str, t_s: float, t_e: float, strategies: Sequence[dict],
                          min_share: float = RESPONSE_MIN_SHARE) -> str:
    dur = max(t_e - t_s, 1e-9)
    share: dict[str, float] = {}
    dz_share: dict[int, dict[str, float]] = {1: {}, -1: {}}
    for s in strategies:
        o = min(t_e, float(s["t_e"])) - max(t_s, float(s["t_s"]))
        if o <= 0:
            continue
        name = s["strategy"]
        share[name] = share.get(name, 0.0) + o / dur
        d = s.get("direction", [0, 0, 0])
        dz = int(d[2]) if len(d) > 2 else 0
        if dz:
            dz_share[dz][name] = dz_share[dz].get(name, 0.0) + o / dur
    moving = {k: v for k, v in share.items() if k != "stable_hold"}
    best = max(moving.items(), key=lambda kv: (kv[1], kv[0]), default=("stable_hold", 0.0))
    if kind == "contamination":
        return "contamination_withdrawal" if share.get("contamination_withdrawal", 0) > 0 else "stable_hold"
    if kind == "visibility":
        return "visibility_mild_retreat" if share.get("visibility_mild_retreat", 0) > 0 else "stable_hold"
    resp = best[0] if best[1] >= min_share else "stable_hold"
    if kind == "depth":
        want = 1 if subtype == "advance" else -1
        dzb = max(dz_share[want].items(), key=lambda kv: (kv[1], kv[0]), default=("", 0.0))
        if dzb[1] >= min_share:
            resp = dzb[0]
    return resp


def load_truth_file(path: str | Path) -> dict[str, Any]:
    t = json.loads(Path(path).read_text())
    if not str(t.get("format", "")).startswith("lapcam-procedure-truth/"):
        raise ValueError(f"{path}: not a procedure truth sidecar")
    return t


def reference_labels(types: Sequence[str], subtypes: Sequence[str], t_s: Sequence[float], t_e: Sequence[float],
                     truth: dict[str, Any], thr: float = 0.5) -> tuple[list[str], np.ndarray]:
    """Labels of one procedure's detected events and whether each came from a match (True) or the fallback."""
    n = len(types)
    out: list[str | None] = [None] * n
    matched = np.zeros(n, bool)
    tev = truth["events"]
    if any("response" not in e for e in tev):
        raise ValueError("truth sidecar has no 'response' per event: run scripts/label_truth_responses.py on it")
    for kind in sorted(set(types)):
        pi = [i for i in range(n) if types[i] == kind]
        ti = [j for j, e in enumerate(tev) if e["type"] == kind]
        pairs = match_intervals([(t_s[i], t_e[i]) for i in pi], [(tev[j]["t_s"], tev[j]["t_e"]) for j in ti], thr)
        for a, b, _v in pairs:
            out[pi[a]] = tev[ti[b]]["response"]
            matched[pi[a]] = True
    for i in range(n):
        if out[i] is None:
            out[i] = response_for_interval(types[i], subtypes[i], float(t_s[i]), float(t_e[i]), truth["strategies"])
    return [str(o) for o in out], matched
