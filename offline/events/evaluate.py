"""Event-detection evaluation against the simulator's truth sidecars (paper, Section IV-B).

Matching, per bag and per class: predicted and true intervals of the same type are
paired greedily by decreasing tIoU, one to one; a pair with tIoU >= 0.5 is a true
positive.  Precision = TP / predicted, recall = TP / true, F1 their harmonic mean;
counts are summed over bags before the ratios (micro average); mean tIoU is over
the matched pairs.  Subtypes (advance / retreat, ...) do not take part in the
matching; the agreement of the depth direction is reported separately.

Depth MAE.  z~ is relative (flow scale), so it is scaled to the truth per bag by the
median ratio k = median(z_true) / median(z~) over the frames (the stated choice: one
scale factor per bag, no offset, no drift correction).  Two figures:
- ``depth_change_mae_mm``: over the *annotated* depth intervals, |k Delta z~ -
  Delta z_true| with Delta = value at t_e minus value at t_s (the paper's "error of
  the estimated distance change over the annotated interval");
- ``depth_mae_mm``: mean |k z~(t) - z_true(t)| over all frames.
Truth depth is taken to be in metres (the sidecar's convention); reported in mm.

The truth sidecar ``<bag>/truth.json`` is read here only, never by the parser.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .intervals import tiou
from .representation import EVENT_TYPES, Event

__all__ = ["Interval", "match_intervals", "ClassCounts", "BagEvaluation", "evaluate_bag",
           "summarize", "depth_errors", "load_truth", "format_table"]


@dataclass
class Interval:
    type: str
    t_s: float
    t_e: float
    subtype: str = ""


def _as_intervals(evs: Iterable[Any]) -> list[Interval]:
    out = []
    for e in evs:
        if isinstance(e, Interval):
            out.append(e)
        elif isinstance(e, Event):
            out.append(Interval(e.type, e.t_s, e.t_e, e.subtype))
        elif isinstance(e, dict):
            out.append(Interval(str(e["type"]), float(e["t_s"]), float(e["t_e"]), str(e.get("subtype", ""))))
        else:
            a = tuple(e)
            out.append(Interval(str(a[0]), float(a[1]), float(a[2]), str(a[3]) if len(a) > 3 else ""))
    return out


def match_intervals(pred: Sequence[tuple[float, float]], true: Sequence[tuple[float, float]],
                    thr: float = 0.5) -> list[tuple[int, int, float]]:
    """Greedy one-to-one matching by decreasing tIoU; returns (i_pred, i_true, tIoU) with tIoU >= thr."""
    cand = []
    for i, p in enumerate(pred):
        for j, q in enumerate(true):
            v = tiou(p, q)
            if v >= thr - 1e-12:
                cand.append((v, i, j))
    cand.sort(key=lambda c: (-c[0], c[1], c[2]))
    used_p: set[int] = set()
    used_t: set[int] = set()
    out = []
    for v, i, j in cand:
        if i in used_p or j in used_t:
            continue
        used_p.add(i)
        used_t.add(j)
        out.append((i, j, v))
    return out


@dataclass
class ClassCounts:
    tp: int = 0
    n_pred: int = 0
    n_true: int = 0
    tious: list[float] = field(default_factory=list)
    subtype_agree: int = 0

    @property
    def precision(self) -> float:
        return self.tp / self.n_pred if self.n_pred else float("nan")

    @property
    def recall(self) -> float:
        return self.tp / self.n_true if self.n_true else float("nan")

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        if not (np.isfinite(p) and np.isfinite(r)):
            return float("nan")
        return 2 * p * r / (p + r) if p + r > 0 else 0.0

    @property
    def mean_tiou(self) -> float:
        return float(np.mean(self.tious)) if self.tious else float("nan")

    def add(self, o: "ClassCounts") -> None:
        self.tp += o.tp
        self.n_pred += o.n_pred
        self.n_true += o.n_true
        self.tious += o.tious
        self.subtype_agree += o.subtype_agree

    def as_dict(self) -> dict[str, float]:
        return {"tp": self.tp, "n_pred": self.n_pred, "n_true": self.n_true,
                "precision": self.precision, "recall": self.recall, "f1": self.f1,
                "mean_tiou": self.mean_tiou, "subtype_agree": self.subtype_agree}


@dataclass
class BagEvaluation:
    name: str
    classes: dict[str, ClassCounts]
    depth_change_abs_err_mm: list[float] = field(default_factory=list)
    depth_mae_mm: float = float("nan")
    depth_scale: float = float("nan")


def _norm_subtype(s: str) -> str:
    """'advance' / 'retreat' when the name says so (truth may say e.g. 'advance_to_tool')."""
    s = s.lower()
    for key in ("advance", "retreat"):
        if key in s:
            return key
    return s


def depth_errors(t: np.ndarray, z_rel: np.ndarray, truth_t: Sequence[float], truth_z: Sequence[float],
                 intervals: Sequence[tuple[float, float]]) -> tuple[list[float], float, float]:
    """(|k dz~ - dz_true| per interval in mm, frame MAE in mm, k) with k the median ratio."""
    t = np.asarray(t, float)
    z = np.asarray(z_rel, float)
    tt = np.asarray(truth_t, float)
    zt = np.asarray(truth_z, float)
    if tt.size < 2 or t.size < 2:
        return [], float("nan"), float("nan")
    sel = (t >= tt[0]) & (t <= tt[-1])
    if not sel.any():
        return [], float("nan"), float("nan")
    zt_at = np.interp(t[sel], tt, zt)
    k = float(np.median(zt_at) / np.median(z[sel]))
    mae = float(np.mean(np.abs(k * z[sel] - zt_at))) * 1000.0
    errs = []
    for a, b in intervals:
        de = k * (np.interp(b, t, z) - np.interp(a, t, z))
        dt_ = np.interp(b, tt, zt) - np.interp(a, tt, zt)
        errs.append(float(abs(de - dt_)) * 1000.0)
    return errs, mae, k


def evaluate_bag(pred: Iterable[Any], truth: dict[str, Any], name: str = "",
                 z_t: np.ndarray | None = None, z_rel: np.ndarray | None = None,
                 thr: float = 0.5, t_offset: float = 0.0) -> BagEvaluation:
    """Evaluate one bag. ``truth``: the sidecar dict; ``z_t``, ``z_rel``: the parser's z~.

    ``t_offset`` is added to predicted times to bring them onto the truth's clock.
    """
    P = _as_intervals(pred)
    T = _as_intervals(truth.get("events", []))
    classes: dict[str, ClassCounts] = {}
    for c in EVENT_TYPES:
        ps = [e for e in P if e.type == c]
        ts = [e for e in T if e.type == c]
        m = match_intervals([(e.t_s + t_offset, e.t_e + t_offset) for e in ps], [(e.t_s, e.t_e) for e in ts], thr)
        cc = ClassCounts(tp=len(m), n_pred=len(ps), n_true=len(ts), tious=[v for _, _, v in m])
        cc.subtype_agree = sum(1 for i, j, _ in m if _norm_subtype(ps[i].subtype) == _norm_subtype(ts[j].subtype))
        classes[c] = cc
    ev = BagEvaluation(name, classes)
    d = truth.get("depth") or {}
    if z_t is not None and z_rel is not None and d.get("t") and d.get("z"):
        ivs = [(e.t_s, e.t_e) for e in T if e.type == "depth"]
        errs, mae, k = depth_errors(np.asarray(z_t) + t_offset, z_rel, d["t"], d["z"], ivs)
        ev.depth_change_abs_err_mm, ev.depth_mae_mm, ev.depth_scale = errs, mae, k
    return ev


def summarize(evals: Sequence[BagEvaluation]) -> dict[str, Any]:
    tot = {c: ClassCounts() for c in EVENT_TYPES}
    errs: list[float] = []
    maes = []
    for e in evals:
        for c in EVENT_TYPES:
            tot[c].add(e.classes[c])
        errs += e.depth_change_abs_err_mm
        if np.isfinite(e.depth_mae_mm):
            maes.append(e.depth_mae_mm)
    per = {c: tot[c].as_dict() for c in EVENT_TYPES}
    f1s = [per[c]["f1"] for c in EVENT_TYPES if np.isfinite(per[c]["f1"])]
    all_t = [v for c in EVENT_TYPES for v in tot[c].tious]
    return {
        "bags": len(evals),
        "classes": per,
        "mean_f1": float(np.mean(f1s)) if f1s else float("nan"),
        "mean_tiou": float(np.mean(all_t)) if all_t else float("nan"),
        "depth_change_mae_mm": float(np.mean(errs)) if errs else float("nan"),
        "depth_change_n": len(errs),
        "depth_mae_mm": float(np.mean(maes)) if maes else float("nan"),
    }


def load_truth(bag: str | Path) -> dict[str, Any] | None:
    p = Path(bag) / "truth.json"
    if not p.is_file():
        return None
    return json.loads(p.read_text())


def format_table(s: dict[str, Any]) -> str:
    lines = [f"{'class':<14}{'P':>7}{'R':>7}{'F1':>7}{'tIoU':>7}{'TP':>6}{'pred':>6}{'true':>6}"]
    for c in EVENT_TYPES:
        d = s["classes"][c]
        lines.append(f"{c:<14}{d['precision']:7.3f}{d['recall']:7.3f}{d['f1']:7.3f}{d['mean_tiou']:7.3f}"
                     f"{d['tp']:6d}{d['n_pred']:6d}{d['n_true']:6d}")
    lines.append(f"mean F1 {s['mean_f1']:.3f}, mean tIoU {s['mean_tiou']:.3f}, bags {s['bags']}")
    lines.append(f"depth: change MAE {s['depth_change_mae_mm']:.2f} mm over {s['depth_change_n']} annotated "
                 f"intervals; frame MAE {s['depth_mae_mm']:.2f} mm (z~ scaled per bag by the median ratio)")
    return "\n".join(lines)
