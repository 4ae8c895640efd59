"""Cluster evaluation against the simulator's expert responses (paper Section IV-B).

Labels: offline.mining.labels (tIoU >= 0.5 match to a truth event, else the same
response rule on the detected interval).  Figures: purity, NMI and the intra-cluster
variance of a_i = (Delta z, Delta u, Delta v) of the normalised descriptor (the
paper's depth deviation and flow directionality, on the common robust scale).
In-sample: ``fit_predict`` on a set; out-of-sample: fit on the tuning procedures,
``predict`` on held-out ones.  Baselines on the same events (X = the miner's weighted descriptor; the paper's plain
x_k rows say what the weighting does): k-means on X,
spectral clustering on S, plain symmetric NMF on S (unit weights), the event type,
and a hand rule (type x direction label); ablations switch off one WSBGC part.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from offline.events.representation import FEATURE_NAMES

from .features import EventTable, find_event_files, load_event_files
from .graph import masked_cosine_knn
from .kmeans import kmeans
from .labels import load_truth_file, reference_labels
from .metrics import intra_cluster_variance, nmi, purity
from .miner import StrategyMiner
from .params import MiningParams
from .snmf import wsnmf
from .wsbgc import degree_normalise

__all__ = ["load_labelled", "scores", "spectral_clustering", "baselines", "evaluate_sets", "ABLATIONS"]

_ACT = [FEATURE_NAMES.index(n) for n in ("delta_z", "delta_u", "delta_v")]
ABLATIONS = {"WSBGC without self-expression": {"use_self_expression": False},
             "WSBGC without attention embedding": {"use_embedding": False},
             "WSBGC without confidence weights": {"use_confidence": False}}


def load_labelled(dirs: Sequence[str | Path]) -> tuple[EventTable, list[str], np.ndarray]:
    """Events of every procedure under ``dirs`` (DIR/events/*.events.json, DIR/<name>/truth.json)."""
    files = [f for d in dirs for f in find_event_files(d)]
    tb = load_event_files(files)
    labels: list[str] = [""] * len(tb)
    matched = np.zeros(len(tb), bool)
    for v, f in enumerate(files):
        name = tb.videos[v]
        truth = Path(f).parent.parent / name / "truth.json"
        tr = load_truth_file(truth)
        idx = np.flatnonzero(tb.video == v)
        lab, m = reference_labels(tb.types[idx].tolist(), tb.subtypes[idx].tolist(), tb.t_s[idx], tb.t_e[idx], tr)
        for i, l_, mm in zip(idx, lab, m):
            labels[i], matched[i] = l_, mm
    return tb, labels, matched


def scores(clusters: Sequence, labels: Sequence, x_norm: np.ndarray) -> dict[str, float]:
    return {"purity": round(purity(clusters, labels), 4), "nmi": round(nmi(clusters, labels), 4),
            "var_intra": round(intra_cluster_variance(clusters, x_norm[:, _ACT]), 4),
            "clusters": int(len(set(np.asarray(clusters).tolist())))}


def spectral_clustering(S: sp.spmatrix, K: int, seed: int = 0) -> np.ndarray:
    """Normalised spectral clustering (Ng-Jordan-Weiss) on the sparse affinity."""
    n = S.shape[0]
    Sn, _ = degree_normalise(sp.csr_matrix(S) + sp.eye(n) * 1e-6)
    vals, vecs = eigsh(Sn, k=min(K, n - 2), which="LA", v0=np.random.default_rng(seed).random(n))
    Y = vecs / np.maximum(np.linalg.norm(vecs, axis=1, keepdims=True), 1e-12)
    return kmeans(Y, K, n_init=5, seed=seed)[0]


def baselines(X: np.ndarray, M: np.ndarray, types: Sequence[str], directions: np.ndarray, K: int, knn: int,
              seed: int = 0) -> dict[str, np.ndarray]:
    S = masked_cosine_knn(X, M, knn)
    Sn, _ = degree_normalise(S)
    U, _, _ = wsnmf(sp.coo_matrix(Sn), None, K, 1.0, iters=300, seed=seed)
    return {"k-means on X": kmeans(X, K, n_init=5, seed=seed)[0],
            "spectral clustering on S": spectral_clustering(S, K, seed),
            "symmetric NMF on S": U.argmax(1),
            "event type alone": np.asarray(types),
            "hand rule: type x direction label": np.array([f"{t}|{tuple(d)}" for t, d in zip(types, directions)])}


def evaluate_sets(tune_dirs: Sequence[str | Path], heldout_dirs: Sequence[str | Path], params: MiningParams | None = None,
                  ks: Sequence[int] = (8, 10, 12, 14, 16), with_ablations: bool = True,
                  say=print) -> dict[str, Any]:
    p = params or MiningParams()
    tb_t, lab_t, m_t = load_labelled(tune_dirs)
    tb_h, lab_h, m_h = load_labelled(heldout_dirs)
    out: dict[str, Any] = {"tune": {"procedures": tb_t.videos, "events": len(tb_t), "matched": int(m_t.sum()),
                                    "label_counts": _counts(lab_t)},
                           "heldout": {"procedures": tb_h.videos, "events": len(tb_h), "matched": int(m_h.sum()),
                                       "label_counts": _counts(lab_h)}}
    K = p.wsbgc.n_clusters
    rows: dict[str, dict[str, Any]] = {}

    def fit_eval(name: str, **override: Any) -> StrategyMiner:
        nonlocal p
        t0 = time.perf_counter()
        m = StrategyMiner(p, **override).fit(tb_t)
        ins_t = scores(m.labels_, lab_t, m.x_norm_)
        xh = m.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video)
        oos = scores(m.predict(tb_h), lab_h, xh)
        mh = StrategyMiner(p, **override).fit(tb_h)
        ins_h = scores(mh.labels_, lab_h, mh.x_norm_)
        rows[name] = {"in_sample_tune": ins_t, "in_sample_heldout": ins_h, "out_of_sample_heldout": oos,
                      "wall_s": round(time.perf_counter() - t0, 1)}
        say(f"{name}: in-sample tune {ins_t}, in-sample held-out {ins_h}, out-of-sample {oos}")
        return m

    main = fit_eval("WSBGC")
    if with_ablations:
        for name, kw in ABLATIONS.items():
            fit_eval(name, **kw)
        # the paper's plain x_k: no group weights, no type block
        plain = MiningParams.from_dict({**p.to_dict(), "graph": {
            **p.to_dict()["graph"], "type_weight": 0.0,
            "group_weights": {g: 1.0 for g in p.graph.group_weights}}})
        keep, p = p, plain
        fit_eval("WSBGC on the paper's x_k (unweighted, no type)")
        tb_p = StrategyMiner(plain)
        Xp, _ = tb_p.features(tb_h, fit=True)
        rows["k-means on the paper's x_k"] = {"in_sample_heldout": scores(
            kmeans(Xp, K, n_init=5, seed=p.wsbgc.random_state)[0], lab_h,
            tb_p.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video))}
        Xq, _ = tb_p.features(tb_t, fit=True)
        rows["k-means on the paper's x_k"]["in_sample_tune"] = scores(
            kmeans(Xq, K, n_init=5, seed=p.wsbgc.random_state)[0], lab_t,
            tb_p.scaler_.transform(tb_t.x, tb_t.mask, tb_t.video))
        p = keep
    # baselines: in-sample on each set (spectral / SymNMF / the rules have no predict);
    # k-means also out-of-sample (nearest centre)
    for split, tb, lab in (("tune", tb_t, lab_t), ("heldout", tb_h, lab_h)):
        mm = StrategyMiner(p)
        X, M = mm.features(tb, fit=True)
        xn = mm.scaler_.transform(tb.x, tb.mask, tb.video)
        from .knowledge_base import direction_labels
        from .miner import metric_depth_flags

        d = direction_labels(tb.x, metric_depth_flags(tb), p.kb)
        for name, cl in baselines(X, M, tb.types, d, K, p.graph.knn, p.wsbgc.random_state).items():
            rows.setdefault(name, {})[f"in_sample_{split}"] = scores(cl, lab, xn)
    mm = StrategyMiner(p)
    Xt, _ = mm.features(tb_t, fit=True)
    _, C, _ = kmeans(Xt, K, n_init=5, seed=p.wsbgc.random_state)
    Xh, _ = mm.features(tb_h, fit=False)
    kh = ((Xh[:, None, :] - C[None]) ** 2).sum(-1).argmin(1)
    rows["k-means on X"]["out_of_sample_heldout"] = scores(kh, lab_h, mm.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video))
    out["table"] = rows
    # K ablation
    kab = []
    for k in ks:
        pk = MiningParams.from_dict({**p.to_dict(), "wsbgc": {**p.to_dict()["wsbgc"], "n_clusters": int(k)}})
        m = StrategyMiner(pk).fit(tb_t)
        xh = m.scaler_.transform(tb_h.x, tb_h.mask, tb_h.video)
        kab.append({"K": int(k), "in_sample_tune": scores(m.labels_, lab_t, m.x_norm_),
                    "out_of_sample_heldout": scores(m.predict(tb_h), lab_h, xh)})
        say(f"K={k}: {kab[-1]}")
    out["k_ablation"] = kab
    kb = main.knowledge_base(tb_t)
    out["knowledge_base"] = [{"cluster": s["cluster"], "name": s["name"], "size": s["size"],
                              "dominant_type": s["dominant_type"], "direction": s["direction"],
                              "majority_label": _majority(main.labels_, lab_t, s["id"])} for s in kb["strategies"]]
    return out


def _counts(labels: Sequence[str]) -> dict[str, int]:
    from collections import Counter

    return dict(Counter(labels).most_common())


def _majority(clusters: np.ndarray, labels: Sequence[str], k: int) -> dict[str, Any]:
    from collections import Counter

    lab = [l_ for c, l_ in zip(clusters, labels) if c == k]
    if not lab:
        return {}
    name, n = Counter(lab).most_common(1)[0]
    return {"label": name, "share": round(n / len(lab), 3)}
