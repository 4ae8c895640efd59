"""Every parameter of the strategy miner in one dataclass tree (``config/mining.json``).

Values marked "paper" are Section III-B..D's; the others are choices the paper leaves
open, each explained in docs/mining.md.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lapcam_nodes.core.params import from_nested

__all__ = ["GraphParams", "WSBGCParams", "KnowledgeBaseParams", "DatasetParams", "MiningParams",
           "load_params"]


@dataclass
class GraphParams:
    """Attributed event graph (A, X, S), Section III-B."""

    delta_t: float = 0.5            # s, Seq(i, j): 0 <= t_j^s - t_i^e <= delta_t (paper)
    delta_ovl: float = 0.1          # s, Ovl(i, j): overlap >= delta_ovl (paper: "minimum overlap")
    knn: int = 20                   # top-k neighbours of S (paper)
    min_shared_dims: int = 3        # S_ij = 0 when fewer valid dimensions are shared
    eps: float = 1e-9
    # Per-group weights applied to x_k before the similarity (all 1 = the paper's plain x_k;
    # state 0.3 / act 3 with the soft-direction action chosen on the tuning procedures,
    # docs/mining.md "Descriptor weighting").
    group_weights: dict[str, float] = field(default_factory=lambda: {
        "kin": 0.3, "bio": 0.3, "nav": 0.3, "vis": 0.3, "time": 0.3, "act": 3.0})
    # One-hot event type appended to x_k (weight; 0 = off): the type is known for
    # every event and masked cosine cannot see it (two types sharing only "act" look alike).
    type_weight: float = 2.0
    # How the action block (Delta u, Delta v, Delta z) enters the similarity:
    # "normalised": as x_k (the paper's hierarchical normalisation);
    # "soft_direction": tanh(Delta / deadband) of the raw action (kb deadbands), i.e. a
    # smooth version of the direction label d_i that Section III-D derives from it;
    # "direction": d_i itself (-1 / 0 / +1 per axis outside the deadbands).
    action_encoding: str = "soft_direction"
    # Context block: share of the event covered by a detected contamination / visibility
    # event (widened by context_pad_s), times context_weight (0 = off; docs/mining.md).
    context_weight: float = 2.0
    context_pad_s: float = 1.0


@dataclass
class WSBGCParams:
    """Weighted symmetric boosted graph clustering, Section III-C."""

    n_clusters: int = 12            # K (paper)
    mu: float = 0.5                 # G_A = mu S + (1 - mu) A
    lam: float = 0.5                # G_R = lam S_c + (1 - lam) S
    alpha: float = 0.05             # l1 weight of the self-expression
    se_iters: int = 200             # projected-gradient iterations of the self-expression
    embed_dim: int = 16             # GAAE embedding size
    hidden_dim: int = 32
    gaae_layers: int = 1            # attention layers of the encoder (paper: one)
    gaae_epochs: int = 100
    gaae_lr: float = 0.01
    gaae_max_degree: int = 10       # encoder graph: each node's strongest G_R edges (0: all), symmetrised
    gaae_tol: float = 0.0           # early stop: relative loss fall over 10 epochs below (0: all epochs)
    neg_ratio: float = 1.0          # sampled non-edges per edge in the reconstruction loss
    embed_knn: int = 20             # kNN graph in embedding space fed to the NMF
    embed_mix: float = 0.5          # NMF graph = embed_mix * G_Z + (1 - embed_mix) * G_R
    w_edge: float = 1.0             # confidence weight of an edge seen by one relation
    w_agree: float = 1.0            # added per extra relation (A, S, S_c) that agrees
    w_zero: float = 1.0             # weight of the unobserved (zero) entries
    nmf_iters: int = 300
    nmf_tol: float = 1e-4           # relative objective change that stops the NMF
    nmf_restarts: int = 1           # restart 0 starts from k-means on the embedding; others random
    temporal_weight: float = 0.0    # beta: the factorised graph is G + beta A (0: A only through G_A)
    use_self_expression: bool = True
    use_embedding: bool = True
    use_confidence: bool = True
    random_state: int = 0


@dataclass
class KnowledgeBaseParams:
    """Direction deadbands and naming rules, Section III-D."""

    lateral_source: str = "pan"     # du, dv labels: "pan": the camera's own pan over the event (joint
                                    # states; image motion for events without them), "image": the image's
                                    # background motion (x_k's Delta u, Delta v) always
    pan_deadband_deg: float = 2.5   # |pan| below: 0 (chosen on the tuning procedures, between the pans of events
                                    # without a lateral command and of those with one)
    dz_source: str = "axial"        # dz labels: "axial": the camera's travel along its axis over the event (joint
                                    # states; deadband dz_deadband_m; the depth signal for events without them),
                                    # "depth": x_k's Delta z (the parser's working distance) always
    du_deadband_px: float = 15.0    # |Delta u| (working px, background motion) below: 0
    dv_deadband_px: float = 15.0
    dz_deadband_rel: float = 0.04   # |Delta z| / median event |z| scale below: 0 (see docs)
    dz_deadband_m: float = 0.004    # absolute deadband when z is metric (parallax depth) and for the axial travel
    small_motion_px: float = 25.0   # median |(Delta u, Delta v)| below: "small" (re-centring / local)
    composite_ratio: float = 0.45   # minor / major lateral component above: diagonal / composite


@dataclass
class DatasetParams:
    """Supervision dataset, Section III-D."""

    rate_hz: float = 10.0           # frames sampled inside the event intervals (paper)
    split: tuple[float, float, float] = (0.7, 0.15, 0.15)   # train / val / test, by procedure
    seed: int = 0
    balance_zero: bool = True       # zero-direction samples downsampled to the non-zero count (paper)
    frame_size: tuple[int, int] = (0, 0)   # (w, h) to resize to; (0, 0): as recorded


@dataclass
class MiningParams:
    graph: GraphParams = field(default_factory=GraphParams)
    wsbgc: WSBGCParams = field(default_factory=WSBGCParams)
    kb: KnowledgeBaseParams = field(default_factory=KnowledgeBaseParams)
    dataset: DatasetParams = field(default_factory=DatasetParams)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> "MiningParams":
        """Full or partial dict (unknown keys are an error: a typo must not pass silently)."""
        return from_nested(cls, d)


def load_params(path: str | Path | None) -> MiningParams:
    if path is None:
        return MiningParams()
    return MiningParams.from_dict(json.loads(Path(path).read_text()))
