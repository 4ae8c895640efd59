"""The whole miner: events table -> normalised X -> (A, X, S) -> WSBGC -> knowledge base.

``StrategyMiner`` keeps what a new procedure's events need to be placed among the
mined strategies (the fitted normalisation, the weights, the WSBGC state), so
``predict`` on held-out procedures is the out-of-sample evaluation and a picklable
object is what ``python -m offline.mining run`` saves next to the knowledge base.
"""
from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any, Callable

import numpy as np

from .features import EventTable, FeatureScaler, context_features, weighted_features
from .graph import temporal_adjacency
from .knowledge_base import build_knowledge_base, camera_action, direction_labels
from .params import MiningParams
from .wsbgc import WSBGC

__all__ = ["StrategyMiner", "metric_depth_flags", "wsbgc_from_params"]


def metric_depth_flags(table: EventTable) -> np.ndarray:
    """Per event: is Delta z metric (parallax depth on in that procedure's parse)?"""
    per_video = np.array([str(i.get("parallax_depth", "off")) == "on" for i in table.infos] or [False])
    return per_video[table.video] if len(table.infos) else np.zeros(len(table), bool)


def wsbgc_from_params(p: MiningParams, **override: Any) -> WSBGC:
    w = asdict(p.wsbgc)
    w.update(override)
    return WSBGC(n_clusters=w["n_clusters"], mu=w["mu"], lam=w["lam"], alpha=w["alpha"], knn=p.graph.knn,
                 min_shared_dims=p.graph.min_shared_dims, se_iters=w["se_iters"], embed_dim=w["embed_dim"],
                 hidden_dim=w["hidden_dim"], gaae_layers=w["gaae_layers"], gaae_epochs=w["gaae_epochs"], gaae_lr=w["gaae_lr"], gaae_tol=w["gaae_tol"], gaae_max_degree=w["gaae_max_degree"],
                 neg_ratio=w["neg_ratio"], embed_knn=w["embed_knn"], embed_mix=w["embed_mix"], w_edge=w["w_edge"],
                 w_agree=w["w_agree"], w_zero=w["w_zero"], nmf_iters=w["nmf_iters"], nmf_tol=w["nmf_tol"],
                 nmf_restarts=w["nmf_restarts"], temporal_weight=w["temporal_weight"], use_self_expression=w["use_self_expression"],
                 use_embedding=w["use_embedding"], use_confidence=w["use_confidence"],
                 random_state=w["random_state"])


def soft_direction_action(xn: np.ndarray, x_raw: np.ndarray, mask: np.ndarray, metric: np.ndarray,
                          kb: Any, hard: bool = False, pan: np.ndarray | None = None,
                          axial: np.ndarray | None = None) -> np.ndarray:
    """Replace the action block by tanh(motion / deadband) of `knowledge_base.camera_action` (the
    camera-command sign; the camera's own pan / axial travel where an event has them and ``kb``
    takes them, as the labels do), state block re-scaled so that the state part keeps its unit
    norm: the row is then [state (norm 1) || soft direction]."""
    from offline.events.representation import FEATURE_NAMES

    act = [FEATURE_NAMES.index(n) for n in ("delta_u", "delta_v", "delta_z")]
    out = xn.copy()
    st = np.ones(xn.shape[1], bool)
    st[act] = False
    nrm = np.linalg.norm(out[:, st], axis=1, keepdims=True)
    out[:, st] = np.where(nrm > 0, out[:, st] / np.where(nrm > 0, nrm, 1.0), 0.0)
    a, band = camera_action(x_raw, metric, kb, pan, axial)
    r = a / band
    out[:, act] = np.sign(r) * (np.abs(r) > 1.0) if hard else np.tanh(r)   # hard: the label d_i itself
    return np.where(mask, out, 0.0)


class StrategyMiner:
    def __init__(self, params: MiningParams | None = None, **wsbgc_override: Any) -> None:
        self.params = params or MiningParams()
        self.wsbgc_override = wsbgc_override

    def features(self, table: EventTable, fit: bool = False) -> tuple[np.ndarray, np.ndarray]:
        if fit:
            self.scaler_ = FeatureScaler()
            xn = self.scaler_.fit_transform(table.x, table.mask, table.video)
        else:
            xn = self.scaler_.transform(table.x, table.mask, table.video)
        g = self.params.graph
        if g.action_encoding in ("soft_direction", "direction"):
            xn = soft_direction_action(xn, table.x, table.mask, metric_depth_flags(table), self.params.kb,
                                       hard=g.action_encoding == "direction", pan=table.pan, axial=table.axial)
        elif g.action_encoding != "normalised":
            raise ValueError(f"unknown action_encoding {g.action_encoding!r}")
        # miners pickled before the context block have none (the class default must not stand in for it)
        cw = float(vars(g).get("context_weight", 0.0))
        ctx = context_features(table, float(vars(g).get("context_pad_s", 1.0))) if cw > 0 else None
        return weighted_features(xn, table.mask, table.types, g.group_weights, g.type_weight, ctx, cw)

    def fit(self, table: EventTable, progress: Callable[[str], None] | None = None) -> "StrategyMiner":
        say = progress or (lambda s: None)
        t0 = time.perf_counter()
        self.timings_: dict[str, float] = {}
        say("normalising")
        X, M = self.features(table, fit=True)
        self.x_norm_ = self.scaler_.transform(table.x, table.mask, table.video)
        g = self.params.graph
        say("temporal adjacency")
        t1 = time.perf_counter()
        A = temporal_adjacency(table.t_s, table.t_e, table.video, g.delta_t, g.delta_ovl)
        self.timings_["adjacency_s"] = time.perf_counter() - t1
        say("WSBGC")
        self.model_ = wsbgc_from_params(self.params, **self.wsbgc_override)
        self.model_.fit(X, mask=M, adjacency=A)
        self.labels_ = self.model_.labels_
        self.directions_ = direction_labels(table.x, metric_depth_flags(table), self.params.kb, table.pan, table.axial)
        self.timings_["total_s"] = time.perf_counter() - t0
        return self

    def knowledge_base(self, table: EventTable, provenance: dict[str, Any] | None = None) -> dict[str, Any]:
        self.kb_ = build_knowledge_base(self.labels_, self.x_norm_, table.mask, table.x, table.types,
                                        self.directions_, self.model_.n_clusters, self.params.kb, provenance)
        return self.kb_

    def predict(self, table: EventTable) -> np.ndarray:
        X, M = self.features(table, fit=False)
        return self.model_.predict(X, M)

    def predict_proba(self, table: EventTable) -> np.ndarray:
        X, M = self.features(table, fit=False)
        return self.model_.predict_proba(X, M)
