"""Event-detection evaluation against the simulator's truth sidecars (paper, Section IV-B).

Matching, per bag and per class: predicted and true intervals of the same type are
paired greedily by decreasing tIoU, one to one; a pair with tIoU >= 0.5 is a true
positive.  Precision = TP / predicted, recall = TP / true, F1 their harmonic mean;
counts are summed over bags before the ratios (micro average); mean tIoU is over
the matched pairs.  Subtypes (advance / retreat, ...) do not take part in the
matching; the agreement of the depth direction is reported separately.

Depth errors.  The parser's depth (``depth.depth_signal``) is metric, in metres, when its
source is "parallax" or "fused" (the joint states' camera travel and motion parallax);
with the "image" source (no joint states) it is only relative (flow scale).  Primary
figures, metric, with no scale fitted to the truth (bags with a metric depth only):
- ``depth_change_mae_mm``: over the *annotated* depth intervals, |Delta z - Delta z_true|
  with Delta = value at t_e minus value at t_s (the paper's "error of the estimated
  distance change over the annotated interval");
- ``depth_mae_mm``: mean over bags of the frame MAE |z(t) - z_true(t)|.
Beside them, named as such, the same with z scaled to the truth per bag by the median
ratio k = median(z_true) / median(z) over the frames (one factor per bag, fitted to the
truth, no offset or drift correction): ``depth_change_mae_mm_scaled``,
``depth_mae_mm_scaled`` (every bag with a depth series, relative ones included) and the
per-bag ``depth_scale`` k (about 1 where the metric depth is right).  A bag whose depth
is only relative has NaN metric figures: it is left out of the metric means and counted
(``depth_bags_relative``), never scaled into them.
Truth depth is taken to be in metres (the sidecar's convention); reported in mm.

The truth sidecar ``<bag>/truth.json`` is read here only, never by the parser.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .depth import METRIC_DEPTH_SOURCES
from .intervals import tiou
from .representation import EVENT_TYPES, Event

__all__ = ["Interval", "match_intervals", "ClassCounts", "BagEvaluation", "evaluate_bag",
           "summarize", "DepthErrors", "depth_errors", "depth_summary", "METRIC_DEPTH_SOURCES", "load_truth", "format_table"]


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
    """One bag's figures.  Depth: metric (NaN / empty when the depth is only relative)
    and, beside them, scaled to the truth by the per-bag median ratio ``depth_scale``."""
    name: str
    classes: dict[str, ClassCounts]
    depth_change_abs_err_mm: list[float] = field(default_factory=list)
    depth_mae_mm: float = float("nan")
    depth_change_abs_err_mm_scaled: list[float] = field(default_factory=list)
    depth_mae_mm_scaled: float = float("nan")
    depth_scale: float = float("nan")
    depth_source: str = ""          # depth_signal's source; "" when no depth was evaluated

    @property
    def depth_metric(self) -> bool:
        return self.depth_source in METRIC_DEPTH_SOURCES


def _norm_subtype(s: str) -> str:
    """'advance' / 'retreat' when the name says so (truth may say e.g. 'advance_to_tool')."""
    s = s.lower()
    for key in ("advance", "retreat"):
        if key in s:
            return key
    return s


@dataclass
class DepthErrors:
    """``change_abs_err_mm`` / ``mae_mm``: metric, no scale fitted (empty / NaN unless
    ``metric``); ``*_scaled``: z scaled to the truth by ``scale`` (the median ratio)."""
    change_abs_err_mm: list[float] = field(default_factory=list)
    mae_mm: float = float("nan")
    change_abs_err_mm_scaled: list[float] = field(default_factory=list)
    mae_mm_scaled: float = float("nan")
    scale: float = float("nan")
    metric: bool = False


def depth_errors(t: np.ndarray, z: np.ndarray, truth_t: Sequence[float], truth_z: Sequence[float],
                 intervals: Sequence[tuple[float, float]], metric: bool = True) -> DepthErrors:
    """Errors of the depth ``z`` (metres when ``metric``, else relative) against the truth.

    Metric: |dz - dz_true| per interval and the frame MAE |z - z_true|, in mm, as measured
    (only when ``metric``).  Scaled (always): the same with k z, k = median(z_true) /
    median(z) over the frames inside the truth's time span.
    """
    t = np.asarray(t, float)
    z = np.asarray(z, float)
    tt = np.asarray(truth_t, float)
    zt = np.asarray(truth_z, float)
    out = DepthErrors(metric=bool(metric))
    if tt.size < 2 or t.size < 2:
        return out
    sel = (t >= tt[0]) & (t <= tt[-1])
    if not sel.any():
        return out
    zt_at = np.interp(t[sel], tt, zt)
    k = float(np.median(zt_at) / np.median(z[sel]))
    out.scale = k
    out.mae_mm_scaled = float(np.mean(np.abs(k * z[sel] - zt_at))) * 1000.0
    if metric:
        out.mae_mm = float(np.mean(np.abs(z[sel] - zt_at))) * 1000.0
    for a, b in intervals:
        de = np.interp(b, t, z) - np.interp(a, t, z)
        dt_ = np.interp(b, tt, zt) - np.interp(a, tt, zt)
        out.change_abs_err_mm_scaled.append(float(abs(k * de - dt_)) * 1000.0)
        if metric:
            out.change_abs_err_mm.append(float(abs(de - dt_)) * 1000.0)
    return out


def evaluate_bag(pred: Iterable[Any], truth: dict[str, Any], name: str = "",
                 z_t: np.ndarray | None = None, z: np.ndarray | None = None,
                 thr: float = 0.5, t_offset: float = 0.0, z_source: str = "image") -> BagEvaluation:
    """Evaluate one bag. ``truth``: the sidecar dict; ``z_t``, ``z``: the parser's depth,
    ``z_source`` depth_signal's source for it: metric (metres) for "parallax" / "fused",
    relative otherwise (the default "image": a depth of unstated source is not taken as metric).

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
    if z_t is not None and z is not None and d.get("t") and d.get("z"):
        ivs = [(e.t_s, e.t_e) for e in T if e.type == "depth"]
        de = depth_errors(np.asarray(z_t) + t_offset, z, d["t"], d["z"], ivs,
                          metric=z_source in METRIC_DEPTH_SOURCES)
        ev.depth_change_abs_err_mm, ev.depth_mae_mm = de.change_abs_err_mm, de.mae_mm
        ev.depth_change_abs_err_mm_scaled, ev.depth_mae_mm_scaled = de.change_abs_err_mm_scaled, de.mae_mm_scaled
        ev.depth_scale, ev.depth_source = de.scale, str(z_source)
    return ev


def _mean(v: Sequence[float]) -> float:
    return float(np.mean(v)) if len(v) else float("nan")


def summarize(evals: Sequence[BagEvaluation]) -> dict[str, Any]:
    """Micro-averaged P / R / F1 / tIoU per class and the depth errors over ``evals``.

    Depth keys: ``depth_change_mae_mm`` / ``depth_change_n`` / ``depth_mae_mm``: metric,
    over the ``depth_bags_metric`` bags whose depth is metric; ``*_scaled``: scaled per bag
    by the median ratio, over all ``depth_bags`` bags with a depth series;
    ``depth_bags_relative``: the names of the bags left out of the metric figures.
    """
    tot = {c: ClassCounts() for c in EVENT_TYPES}
    errs: list[float] = []
    maes: list[float] = []
    errs_s: list[float] = []
    maes_s: list[float] = []
    sources: dict[str, int] = {}
    relative: list[str] = []
    scales: list[float] = []
    for e in evals:
        for c in EVENT_TYPES:
            tot[c].add(e.classes[c])
        if not e.depth_source:
            continue
        sources[e.depth_source] = sources.get(e.depth_source, 0) + 1
        errs_s += e.depth_change_abs_err_mm_scaled
        if np.isfinite(e.depth_mae_mm_scaled):
            maes_s.append(e.depth_mae_mm_scaled)
        if e.depth_metric:
            errs += e.depth_change_abs_err_mm
            if np.isfinite(e.depth_mae_mm):
                maes.append(e.depth_mae_mm)
            if np.isfinite(e.depth_scale):
                scales.append(e.depth_scale)
        else:
            relative.append(e.name)
    per = {c: tot[c].as_dict() for c in EVENT_TYPES}
    f1s = [per[c]["f1"] for c in EVENT_TYPES if np.isfinite(per[c]["f1"])]
    all_t = [v for c in EVENT_TYPES for v in tot[c].tious]
    n_depth = sum(sources.values())
    return {
        "bags": len(evals),
        "classes": per,
        "mean_f1": _mean(f1s),
        "mean_tiou": _mean(all_t),
        # metric, no scale fitted to the truth (bags with a metric depth only)
        "depth_change_mae_mm": _mean(errs),
        "depth_change_n": len(errs),
        "depth_mae_mm": _mean(maes),
        "depth_bags": n_depth,
        "depth_bags_metric": n_depth - len(relative),
        "depth_bags_relative": relative,
        "depth_sources": dict(sorted(sources.items())),
        # the metric bags' median ratio k: how far their scale is from the truth's
        "depth_scale_metric": ({"min": min(scales), "median": float(np.median(scales)), "max": max(scales)}
                               if scales else None),
        # scaled to the truth per bag by the median ratio (a scale fitted to the truth), all depth bags
        "depth_change_mae_mm_scaled": _mean(errs_s),
        "depth_change_n_scaled": len(errs_s),
        "depth_mae_mm_scaled": _mean(maes_s),
    }


def load_truth(bag: str | Path) -> dict[str, Any] | None:
    p = Path(bag) / "truth.json"
    if not p.is_file():
        return None
    return json.loads(p.read_text())


def depth_summary(s: dict[str, Any], strong: Callable[[str], str] = str) -> list[str]:
    """The depth figures of a `summarize` result as sentences: the metric ones first, the bags
    left out of them, then the scaled ones (``strong`` marks the primary numbers, e.g. bold)."""
    nb, nm = s.get("depth_bags", 0), s.get("depth_bags_metric", 0)
    if not nb:
        return ["depth: no bag with a depth series and a truth depth"]
    out = []
    if nm:
        k = s.get("depth_scale_metric") or {}
        out.append(f"depth (metric, no scale fitted; {nm} of {nb} bags): change MAE "
                   + strong(f"{s['depth_change_mae_mm']:.2f} mm")
                   + f" over {s['depth_change_n']} annotated intervals; frame MAE "
                   + strong(f"{s['depth_mae_mm']:.2f} mm")
                   + (f"; median ratio truth/parser {k['median']:.3f} [{k['min']:.3f}, {k['max']:.3f}]" if k else ""))
    else:
        out.append(f"depth (metric): none, no bag has a metric depth ({nb} bags, relative only)")
    rel = s.get("depth_bags_relative") or []
    if rel:
        out.append(f"depth: {len(rel)} bag(s) with a relative depth only (image cue), left out of the metric "
                   f"figures: {', '.join(rel)}")
    src = ", ".join(f"{k} {v}" for k, v in s.get("depth_sources", {}).items())
    out.append(f"depth scaled to the truth per bag (median ratio, a scale fitted to the truth; {nb} bags: {src}): "
               f"change MAE {s['depth_change_mae_mm_scaled']:.2f} mm over {s['depth_change_n_scaled']} annotated "
               f"intervals; frame MAE {s['depth_mae_mm_scaled']:.2f} mm")
    return out


def format_table(s: dict[str, Any]) -> str:
    lines = [f"{'class':<14}{'P':>7}{'R':>7}{'F1':>7}{'tIoU':>7}{'TP':>6}{'pred':>6}{'true':>6}"]
    for c in EVENT_TYPES:
        d = s["classes"][c]
        lines.append(f"{c:<14}{d['precision']:7.3f}{d['recall']:7.3f}{d['f1']:7.3f}{d['mean_tiou']:7.3f}"
                     f"{d['tp']:6d}{d['n_pred']:6d}{d['n_true']:6d}")
    lines.append(f"mean F1 {s['mean_f1']:.3f}, mean tIoU {s['mean_tiou']:.3f}, bags {s['bags']}")
    return "\n".join(lines + depth_summary(s))
