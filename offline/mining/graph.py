"""Attributed event graph (A, X, S) of Section III-B, sparse throughout.

- A: temporal adjacency, A_ij = 1 when j starts within ``delta_t`` after i ends
  (Seq) or the two overlap by >= ``delta_ovl`` (Ovl), same procedure only,
  symmetrised (max(A, A^T)), no self loops.
- S: masked cosine similarity over the dimensions both events have, top-k per row,
  symmetrised (max(S, S^T)).  Computed in row blocks (the M x M matrix never exists),
  so memory is O(block x M + M k).  Negative cosines are not kept: the graph is an
  affinity for a non-negative factorisation (docs/mining.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["EventGraph", "temporal_adjacency", "masked_cosine_knn", "masked_cosine_to", "build_graph"]


@dataclass
class EventGraph:
    A: sp.csr_matrix      # temporal adjacency (0/1)
    X: np.ndarray         # node attributes (normalised x_k, possibly weighted)
    M: np.ndarray         # validity masks
    S: sp.csr_matrix      # top-k masked cosine, symmetrised


def temporal_adjacency(t_s: np.ndarray, t_e: np.ndarray, video: np.ndarray, delta_t: float = 0.5,
                       delta_ovl: float = 0.1) -> sp.csr_matrix:
    """Seq or Ovl within each procedure; O(M log M + edges) by a sweep over start times."""
    n = len(t_s)
    rows: list[int] = []
    cols: list[int] = []
    for v in np.unique(video):
        idx = np.flatnonzero(video == v)
        idx = idx[np.argsort(t_s[idx], kind="stable")]
        s, e = t_s[idx], t_e[idx]
        maxdur = float((e - s).max()) if len(idx) else 0.0
        for a in range(len(idx)):
            # j can only relate to a if it starts after s_a - maxdur (overlap) and before
            # e_a + delta_t (Seq), so each event looks at a bounded window of starts
            lo = int(np.searchsorted(s, s[a] - maxdur - delta_t, side="left"))
            hi = int(np.searchsorted(s, e[a] + delta_t, side="right"))
            b = np.arange(lo, hi)
            b = b[b != a]
            gap = s[b] - e[a]
            seq = (gap >= 0.0) & (gap <= delta_t)
            ovl = np.minimum(e[a], e[b]) - np.maximum(s[a], s[b]) >= delta_ovl
            hit = b[seq | ovl]
            rows.extend(idx[np.full(hit.size, a)].tolist())
            cols.extend(idx[hit].tolist())
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    A = A.maximum(A.T).tocsr()
    A.data[:] = 1.0
    A.setdiag(0)
    A.eliminate_zeros()
    return A


def _masked_cos_block(Xb: np.ndarray, Mb: np.ndarray, X: np.ndarray, M: np.ndarray, min_shared: int,
                      eps: float) -> np.ndarray:
    Mbf, Mf = Mb.astype(np.float32), M.astype(np.float32)
    num = Xb @ X.T                              # masked dims are 0 in x, so this sums the shared ones
    ni = np.sqrt(np.maximum((Xb * Xb) @ Mf.T, 0.0))   # ||m_ij . x_i||
    nj = np.sqrt(np.maximum(Mbf @ (X * X).T, 0.0))    # ||m_ij . x_j||
    sim = num / (ni * nj + eps)
    shared = Mbf @ Mf.T
    sim[shared < min_shared] = 0.0
    return sim


def masked_cosine_knn(X: np.ndarray, M: np.ndarray, k: int = 20, min_shared: int = 3, eps: float = 1e-9,
                      block: int = 2048) -> sp.csr_matrix:
    """Top-k masked cosine per row (self excluded, only positive values), then max(S, S^T)."""
    X = np.asarray(X, np.float32)
    M = np.asarray(M, bool)
    n = X.shape[0]
    k = int(min(k, max(n - 1, 0)))
    if n == 0 or k == 0:
        return sp.csr_matrix((n, n))
    rows, cols, vals = [], [], []
    for b0 in range(0, n, block):
        b1 = min(n, b0 + block)
        sim = _masked_cos_block(X[b0:b1], M[b0:b1], X, M, min_shared, eps)
        sim[np.arange(b1 - b0), np.arange(b0, b1)] = -np.inf
        part = np.argpartition(-sim, k - 1, axis=1)[:, :k]
        v = np.take_along_axis(sim, part, axis=1)
        keep = v > 0
        r = np.repeat(np.arange(b0, b1), k).reshape(-1, k)
        rows.append(r[keep])
        cols.append(part[keep])
        vals.append(v[keep])
    S = sp.csr_matrix((np.concatenate(vals).astype(float), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n))
    return S.maximum(S.T).tocsr()


def masked_cosine_to(Xq: np.ndarray, Mq: np.ndarray, X: np.ndarray, M: np.ndarray, k: int = 20,
                     min_shared: int = 3, eps: float = 1e-9, block: int = 2048) -> sp.csr_matrix:
    """Top-k masked cosine from query events to the reference events (for predict)."""
    nq, n = Xq.shape[0], X.shape[0]
    k = int(min(k, n))
    rows, cols, vals = [], [], []
    X32, Xq32 = np.asarray(X, np.float32), np.asarray(Xq, np.float32)
    for b0 in range(0, nq, block):
        b1 = min(nq, b0 + block)
        sim = _masked_cos_block(Xq32[b0:b1], Mq[b0:b1], X32, M, min_shared, eps)
        part = np.argpartition(-sim, k - 1, axis=1)[:, :k]
        v = np.take_along_axis(sim, part, axis=1)
        keep = v > 0
        r = np.repeat(np.arange(b0, b1), k).reshape(-1, k)
        rows.append(r[keep])
        cols.append(part[keep])
        vals.append(v[keep])
    return sp.csr_matrix((np.concatenate(vals).astype(float), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(nq, n))


def build_graph(X: np.ndarray, M: np.ndarray, t_s: np.ndarray, t_e: np.ndarray, video: np.ndarray,
                delta_t: float = 0.5, delta_ovl: float = 0.1, knn: int = 20, min_shared: int = 3,
                eps: float = 1e-9) -> EventGraph:
    A = temporal_adjacency(t_s, t_e, video, delta_t, delta_ovl)
    S = masked_cosine_knn(X, M, knn, min_shared, eps)
    return EventGraph(A=A, X=np.asarray(X, float), M=np.asarray(M, bool), S=S)
