"""Events of many procedures as one table, and the normalisation fitted once and reused.

``offline.events.representation.normalize`` computes the paper's hierarchical
normalisation (within-video z-score, dataset robust 5-95 % scaling, row l2) over the
videos it is given.  The miner must also place events of *new* procedures in the
same space (``WSBGC.predict``), so ``FeatureScaler`` splits it into ``fit`` (the
dataset percentiles) and ``transform`` (the same steps with the stored percentiles);
``fit_transform`` on a set of videos equals ``normalize`` on them (tested).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from offline.events.params import RepresentationParams
from offline.events.representation import EVENT_TYPES, FEATURE_GROUPS, FEATURE_NAMES

__all__ = ["EventTable", "FeatureScaler", "load_event_files", "find_event_files", "weighted_features",
           "context_features", "CONTEXT_KINDS"]

CONTEXT_KINDS = ("contamination", "visibility")

FORMAT = "lapcam-events/1"


@dataclass
class EventTable:
    """M events of several procedures: raw x_k, masks, types, times, procedure ids."""

    x: np.ndarray                     # M x d raw x_k (masked dims 0)
    mask: np.ndarray                  # M x d bool
    types: np.ndarray                 # M  str
    subtypes: np.ndarray              # M  str
    t_s: np.ndarray                   # M  s from the procedure's first frame
    t_e: np.ndarray
    video: np.ndarray                 # M  int index into ``videos``
    videos: list[str] = field(default_factory=list)    # procedure names
    sources: list[str] = field(default_factory=list)   # events file per procedure
    infos: list[dict[str, Any]] = field(default_factory=list)
    pan: np.ndarray | None = None     # M x 2 the camera's own pan (rad, +x right, +y down); NaN: unknown
    axial: np.ndarray | None = None   # M the camera's travel along its axis (m, + advance); NaN: unknown

    def __post_init__(self):
        if self.pan is None:
            self.pan = np.full((len(self.x), 2), np.nan)
        if self.axial is None:
            self.axial = np.full(len(self.x), np.nan)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def subset(self, idx: np.ndarray) -> "EventTable":
        idx = np.asarray(idx)
        return EventTable(self.x[idx], self.mask[idx], self.types[idx], self.subtypes[idx], self.t_s[idx],
                          self.t_e[idx], self.video[idx], list(self.videos), list(self.sources), list(self.infos),
                          self.pan[idx], self.axial[idx])

    def by_video(self) -> list[np.ndarray]:
        return [np.flatnonzero(self.video == v) for v in range(len(self.videos))]

    @classmethod
    def concat(cls, tables: Sequence["EventTable"]) -> "EventTable":
        xs, vids, names, srcs, infos = [], [], [], [], []
        off = 0
        for tb in tables:
            xs.append(tb)
            vids.append(tb.video + off)
            names += tb.videos
            srcs += tb.sources
            infos += tb.infos
            off += len(tb.videos)
        d = len(FEATURE_NAMES)
        cat = lambda a, empty: np.concatenate(a) if a else empty  # noqa: E731
        return cls(cat([t.x for t in xs], np.zeros((0, d))), cat([t.mask for t in xs], np.zeros((0, d), bool)),
                   cat([t.types for t in xs], np.zeros(0, "<U16")), cat([t.subtypes for t in xs], np.zeros(0, "<U16")),
                   cat([t.t_s for t in xs], np.zeros(0)), cat([t.t_e for t in xs], np.zeros(0)),
                   cat(vids, np.zeros(0, int)), names, srcs, infos, cat([t.pan for t in xs], np.zeros((0, 2))),
                   cat([t.axial for t in xs], np.zeros(0)))

    @classmethod
    def from_events(cls, per_video: Sequence[Sequence[dict[str, Any]]], names: Sequence[str] | None = None
                    ) -> "EventTable":
        """From lists of event dicts (the ``events`` entries of lapcam-events/1 files)."""
        d = len(FEATURE_NAMES)
        rows, masks, ty, st, ts, te, vid, pan, axial = [], [], [], [], [], [], [], [], []
        for v, evs in enumerate(per_video):
            for e in evs:
                pan.append(e.get("pan_rad") or (np.nan, np.nan))
                axial.append(e.get("axial_m", np.nan))
                rows.append(np.asarray(e.get("x", np.zeros(d)), float))
                masks.append(np.asarray(e.get("mask", np.zeros(d)), bool))
                ty.append(str(e["type"]))
                st.append(str(e.get("subtype", "")))
                ts.append(float(e["t_s"]))
                te.append(float(e["t_e"]))
                vid.append(v)
        names = list(names) if names is not None else [f"video_{i}" for i in range(len(per_video))]
        return cls(np.array(rows, float).reshape(-1, d), np.array(masks, bool).reshape(-1, d),
                   np.array(ty, dtype="<U16"), np.array(st, dtype="<U16"), np.array(ts, float),
                   np.array(te, float), np.array(vid, int), names, [""] * len(names), [{} for _ in names],
                   np.array(pan, float).reshape(-1, 2), np.array(axial, float))


def find_event_files(path: str | Path) -> list[Path]:
    """``*.events.json`` under a folder (``DIR/events`` of parse-dir, or the folder itself)."""
    p = Path(path)
    if p.is_file():
        return [p]
    files = sorted(p.glob("*.events.json"))
    if not files and (p / "events").is_dir():
        files = sorted((p / "events").glob("*.events.json"))
    return files


def load_event_files(files: Sequence[str | Path]) -> EventTable:
    per, names, srcs, infos = [], [], [], []
    for f in files:
        d = json.loads(Path(f).read_text())
        if d.get("format") != FORMAT:
            raise ValueError(f"{f}: not a {FORMAT} file")
        if list(d.get("feature_names", FEATURE_NAMES)) != list(FEATURE_NAMES):
            raise ValueError(f"{f}: feature layout differs from this code's FEATURE_NAMES")
        per.append(d["events"])
        names.append(Path(f).name.replace(".events.json", ""))
        srcs.append(str(f))
        infos.append(dict(d.get("info", {})))
    tb = EventTable.from_events(per, names)
    tb.sources, tb.infos = srcs, infos
    return tb


def _zscore_within(x: np.ndarray, m: np.ndarray, video: np.ndarray, eps: float) -> np.ndarray:
    z = np.zeros_like(x)
    for v in np.unique(video):
        r = video == v
        X, M = x[r], m[r]
        Z = np.zeros_like(X)
        for j in range(X.shape[1]):
            mj = M[:, j]
            if mj.any():
                col = X[mj, j]
                Z[mj, j] = (col - col.mean()) / max(float(col.std()), eps)
        z[r] = Z
    return z


@dataclass
class FeatureScaler:
    """Hierarchical normalisation with the dataset percentiles kept (fit / transform)."""

    params: RepresentationParams = field(default_factory=RepresentationParams)
    med_: np.ndarray | None = None
    span_: np.ndarray | None = None

    def fit(self, x: np.ndarray, m: np.ndarray, video: np.ndarray) -> "FeatureScaler":
        p = self.params
        z = _zscore_within(x, m, video, p.zscore_eps)
        d = x.shape[1]
        self.med_, self.span_ = np.zeros(d), np.ones(d)
        for j in range(d):
            col = z[m[:, j], j]
            if col.size:
                lo, mid, hi = np.percentile(col, [p.robust_lo, 50.0, p.robust_hi])
                self.med_[j] = mid
                self.span_[j] = hi - lo if hi - lo > p.zscore_eps else 1.0
        return self

    def transform(self, x: np.ndarray, m: np.ndarray, video: np.ndarray) -> np.ndarray:
        if self.med_ is None:
            raise RuntimeError("FeatureScaler is not fitted")
        p = self.params
        z = _zscore_within(x, m, video, p.zscore_eps)
        r = np.where(m, np.clip((z - self.med_) / self.span_, -p.clip, p.clip), 0.0)
        n = np.linalg.norm(r, axis=1, keepdims=True)
        return np.where(n > 0, r / np.where(n > 0, n, 1.0), 0.0)

    def fit_transform(self, x: np.ndarray, m: np.ndarray, video: np.ndarray) -> np.ndarray:
        return self.fit(x, m, video).transform(x, m, video)

    def to_dict(self) -> dict[str, Any]:
        return {"median": [float(v) for v in self.med_], "span": [float(v) for v in self.span_]}


def context_features(table: "EventTable", pad_s: float = 1.0, kinds: Sequence[str] = CONTEXT_KINDS) -> np.ndarray:
    """M x len(kinds): share of each event's interval covered by a *detected* event of each kind
    (the same procedure, that kind's interval widened by ``pad_s`` on both sides; an event is not
    its own context).  What the temporal relation A says about an event, as an attribute: a depth
    retreat inside a detected cleaning withdrawal or smoke episode is part of that response.
    Uses only the parsed events (never a sidecar).  O(M x events of those kinds per procedure)."""
    n = len(table)
    out = np.zeros((n, len(kinds)))
    dur = np.maximum(table.t_e - table.t_s, 1e-9)
    for v in np.unique(table.video):
        idx = np.flatnonzero(table.video == v)
        for k, kind in enumerate(kinds):
            cj = idx[table.types[idx] == kind]
            if cj.size == 0:
                continue
            ci = idx[table.types[idx] != kind]
            if ci.size == 0:
                continue
            lo = np.maximum(table.t_s[ci][:, None], table.t_s[cj][None] - pad_s)
            hi = np.minimum(table.t_e[ci][:, None], table.t_e[cj][None] + pad_s)
            cover = np.clip(hi - lo, 0.0, None).max(axis=1)
            out[ci, k] = np.minimum(cover / dur[ci], 1.0)
    return out


def weighted_features(xn: np.ndarray, m: np.ndarray, types: np.ndarray, group_weights: dict[str, float],
                      type_weight: float, context: np.ndarray | None = None, context_weight: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Per-group weights on the normalised x_k, plus an optional one-hot type block and an
    optional context block (``context_features`` times ``context_weight``, all dims valid).

    Returns (X, M) for the similarity; with all weights 1, type_weight 0 and no context it is x_k.
    """
    w = np.ones(len(FEATURE_NAMES))
    for g, names in FEATURE_GROUPS.items():
        for n in names:
            w[FEATURE_NAMES.index(n)] = float(group_weights.get(g, 1.0))
    X = xn * w
    M = m.copy()
    if type_weight > 0:
        oh = np.zeros((len(types), len(EVENT_TYPES)))
        for i, t in enumerate(types):
            if t in EVENT_TYPES:
                oh[i, EVENT_TYPES.index(t)] = type_weight
        X = np.hstack([X, oh])
        M = np.hstack([M, np.ones_like(oh, bool)])
    if context is not None and context_weight > 0:
        X = np.hstack([X, context_weight * np.asarray(context, float)])
        M = np.hstack([M, np.ones(np.shape(context), bool)])
    return X, M
