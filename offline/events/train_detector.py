"""Train the learned interaction detector from parsed procedures with annotations.

The labels are the annotated interaction intervals of each procedure (the simulator's
``truth.json``: its ``tool`` says which instrument acted, "primary" or "secondary"), shifted
onto the signals' clock. Only the procedures whose seed is in ``seeds`` are used, so that the
procedures an evaluation reports on stay unseen.

    python -m offline.events train-detector /tmp/lapcam_procedures/tune /tmp/lapcam_procedures/train \
        /tmp/lapcam_procedures/train2 --seeds 0-7,12-19 --out offline/events/models/interaction_tcn.pt
"""
from __future__ import annotations

import datetime as _dt
import json
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

from offline.provenance import git_commit

from .learned_interaction import ROLES, InteractionDetector
from .tune import load_parsed

__all__ = ["training_set", "train_detector", "cross_validate", "DECODE_GRID"]


def training_set(dirs: Iterable[str | Path], seeds: Iterable[int] | None = None):
    """(names, signals, intervals): the parsed procedures under dirs (with truth), their
    annotated interactions as (t_s, t_e, role) on the signals' clock."""
    names, sigs, ivs = [], [], []
    seeds = set(seeds) if seeds is not None else None
    for d in dirs:
        for name, sig, truth, off in load_parsed(d):
            if seeds is not None and int(truth.get("seed", -1)) not in seeds:
                continue
            iv = []
            for e in truth.get("events", []):
                if e.get("type") != "interaction":
                    continue
                role = e.get("tool", "primary")
                iv.append((float(e["t_s"]) - off, float(e["t_e"]) - off, role if role in ROLES else "primary"))
            names.append(name)
            sigs.append(sig)
            ivs.append(iv)
    if not sigs:
        raise FileNotFoundError("no parsed procedure with a truth sidecar matches (dirs, seeds)")
    return names, sigs, ivs


def train_detector(dirs: Sequence[str | Path], out: str | Path, seeds: Iterable[int] | None = None,
                   **params: Any) -> tuple[InteractionDetector, dict[str, Any]]:
    """Fit on the procedures, save the model and a readable JSON beside it; (detector, provenance)."""
    names, sigs, ivs = training_set(dirs, seeds)
    t0 = time.perf_counter()
    det = InteractionDetector(**params).fit(sigs, ivs)
    prov = {"trained": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "code": git_commit("offline"), "procedures": names, "seeds": sorted(seeds) if seeds is not None else "all",
            "dirs": [str(d) for d in dirs], "intervals": sum(len(v) for v in ivs),
            "fit_wall_s": round(time.perf_counter() - t0, 1), "final_loss": [round(x, 4) for x in det.loss_],
            "params": det.get_params()}
    det.provenance_ = prov
    det.save(out, prov)
    Path(out).with_suffix(".json").write_text(json.dumps(prov, indent=1) + "\n")
    return det, prov


DECODE_GRID = {"threshold": (0.4, 0.5, 0.6), "boundary_peak": (0.2, 0.3, 0.4, float("inf")), "t_min_s": (0.4, 0.6)}


def cross_validate(dirs: Sequence[str | Path], seeds: Iterable[int] | None = None, folds: int = 4,
                   **params: Any) -> dict[str, Any]:
    """K-fold cross-validation of the decoding over the training procedures only (fold f holds
    every folds-th procedure out): a net fitted on the others, its probabilities on the held-out
    fold decoded with every combination of DECODE_GRID; TP / predicted / true summed over the
    folds. This is how the decoding defaults were chosen, without looking at evaluation seeds."""
    import itertools
    import math

    from .evaluate import ClassCounts, match_intervals
    from .learned_interaction import decode_intervals

    names, sigs, ivs = training_set(dirs, seeds)
    if len(sigs) < folds:
        raise ValueError(f"{len(sigs)} procedures: fewer than {folds} folds")
    combos = list(itertools.product(*DECODE_GRID.values()))
    counts = {c: [0, 0, 0] for c in combos}
    for f in range(folds):
        val = list(range(f, len(sigs), folds))
        fit = [i for i in range(len(sigs)) if i not in val]
        det = InteractionDetector(**params).fit([sigs[i] for i in fit], [ivs[i] for i in fit])
        for i in val:
            prob = det.predict_proba(sigs[i])
            true = [(a, b) for a, b, _ in ivs[i]]
            for c in combos:
                pred = [(a, b) for a, b, _ in decode_intervals(sigs[i].t, prob, *c)]
                n = counts[c]
                n[0] += len(match_intervals(pred, true))
                n[1] += len(pred)
                n[2] += len(true)
    rows = []
    for c, (tp, npred, ntrue) in counts.items():
        f1 = ClassCounts(tp, npred, ntrue).f1             # the evaluation's F1; no prediction at all: 0
        rows.append({**dict(zip(DECODE_GRID, c)), "tp": tp, "n_pred": npred, "n_true": ntrue,
                     "f1": f1 if math.isfinite(f1) else 0.0})
    rows.sort(key=lambda r: -r["f1"])
    return {"procedures": names, "folds": folds, "params": InteractionDetector(**params).get_params(), "rows": rows}
