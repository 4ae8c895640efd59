"""WSBGC: weighted symmetric boosted graph clustering (paper Section III-C), scikit-learn style.

fit(X, mask=..., adjacency=A):
  1. S   = top-k masked cosine of X (graph.py), symmetrised;
  2. G_A = mu S + (1 - mu) A                                  (boosted graph);
  3. C   = non-negative l1 self-expression of X on G_A's support (selfexpress.py);
     S_c = (C + C') / 2, rescaled to S's mean edge value;
  4. G_R = lam S_c + (1 - lam) S                              (refined graph);
  5. confidence W: on an edge, w_edge + w_agree x (number of relations among A, S,
     S_c that contain it, minus one); w_zero on the unobserved entries;
  6. Z   = graph attention autoencoder on (X, G_R) with the W-weighted reconstruction
     loss (gaae.py); G_Z = top-k cosine graph of Z;
  7. U   = weighted symmetric NMF of the degree-normalised G = embed_mix G_Z +
     (1 - embed_mix) G_R with weights W^2 (snmf.py); labels = argmax U.

predict(X_new, mask_new): each new event gets its top-k masked-cosine neighbours
among the training events, its self-expression over them, its embedding through
the trained encoder with those neighbours, hence its affinity row to the training
events; its memberships minimise the same weighted objective with U fixed
(snmf.project_rows).  Temporal adjacency does not enter predict (a new event has no
temporal neighbours among the training events).

Ablation switches: use_self_expression (lam -> 0), use_embedding (G = G_R),
use_confidence (W = 1 everywhere: plain symmetric NMF weights).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from .gaae import cap_degree, encode_new, train_gaae
from .graph import masked_cosine_knn, masked_cosine_to
from .kmeans import kmeans
from .selfexpress import penalties, self_expression, solve_columns
from .snmf import project_rows, wsnmf

__all__ = ["WSBGC", "topk_cosine", "degree_normalise"]


def topk_cosine(Z: np.ndarray, k: int) -> sp.csr_matrix:
    """Top-k positive cosine graph of embeddings (all dims valid), symmetrised."""
    M = np.ones_like(Z, bool)
    return masked_cosine_knn(Z, M, k, min_shared=1)


def degree_normalise(G: sp.spmatrix) -> tuple[sp.csr_matrix, np.ndarray]:
    d = np.asarray(G.sum(axis=1)).ravel()
    inv = 1.0 / np.sqrt(np.maximum(d, 1e-12))
    D = sp.diags(inv)
    return (D @ G @ D).tocsr(), d


class WSBGC:
    """Graph-boosted clustering of attributed events; see the module docstring."""

    def __init__(self, n_clusters: int = 12, mu: float = 0.5, lam: float = 0.5, alpha: float = 0.05,
                 knn: int = 20, min_shared_dims: int = 3, se_iters: int = 200, embed_dim: int = 16,
                 hidden_dim: int = 32, gaae_layers: int = 1, gaae_epochs: int = 100, gaae_lr: float = 0.01, gaae_tol: float = 0.0, gaae_max_degree: int = 0, neg_ratio: float = 1.0,
                 embed_knn: int = 20, embed_mix: float = 0.5, w_edge: float = 1.0, w_agree: float = 1.0,
                 w_zero: float = 1.0, nmf_iters: int = 300, nmf_tol: float = 1e-5, nmf_restarts: int = 1,
                 temporal_weight: float = 0.0, use_self_expression: bool = True, use_embedding: bool = True, use_confidence: bool = True,
                 random_state: int | None = 0) -> None:
        self.n_clusters = n_clusters
        self.mu = mu
        self.lam = lam
        self.alpha = alpha
        self.knn = knn
        self.min_shared_dims = min_shared_dims
        self.se_iters = se_iters
        self.embed_dim = embed_dim
        self.hidden_dim = hidden_dim
        self.gaae_layers = gaae_layers
        self.gaae_epochs = gaae_epochs
        self.gaae_lr = gaae_lr
        self.gaae_tol = gaae_tol
        self.gaae_max_degree = gaae_max_degree
        self.neg_ratio = neg_ratio
        self.embed_knn = embed_knn
        self.embed_mix = embed_mix
        self.w_edge = w_edge
        self.w_agree = w_agree
        self.w_zero = w_zero
        self.nmf_iters = nmf_iters
        self.nmf_tol = nmf_tol
        self.nmf_restarts = nmf_restarts
        self.temporal_weight = temporal_weight
        self.use_self_expression = use_self_expression
        self.use_embedding = use_embedding
        self.use_confidence = use_confidence
        self.random_state = random_state

    # ------------------------------------------------------------------ sklearn plumbing
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        import inspect

        return {k: getattr(self, k) for k in inspect.signature(self.__init__).parameters}

    def set_params(self, **kw: Any) -> "WSBGC":
        valid = self.get_params()
        for k, v in kw.items():
            if k not in valid:
                raise ValueError(f"invalid parameter {k!r} for WSBGC")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        return f"WSBGC(n_clusters={self.n_clusters}, mu={self.mu}, lam={self.lam}, random_state={self.random_state})"

    @staticmethod
    def _mask(X: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        return (np.asarray(X) != 0) if mask is None else np.asarray(mask, bool)

    # ------------------------------------------------------------------ fit
    def fit(self, X: np.ndarray, y: Any = None, *, mask: np.ndarray | None = None,
            adjacency: sp.spmatrix | None = None) -> "WSBGC":
        X = np.asarray(X, float)
        n = X.shape[0]
        K = int(self.n_clusters)
        if n < K:
            raise ValueError(f"{n} events for {K} clusters")
        seed = 0 if self.random_state is None else int(self.random_state)
        M = self._mask(X, mask)
        tm: dict[str, float] = {}
        clock = [time.perf_counter(), time.process_time()]

        def lap(name: str) -> None:   # wall and CPU seconds per stage (the machine is shared)
            now, cpu = time.perf_counter(), time.process_time()
            tm[name] = round(now - clock[0], 4)
            tm[name.replace("_s", "_cpu_s")] = round(cpu - clock[1], 4)
            clock[0], clock[1] = now, cpu

        A = sp.csr_matrix((n, n)) if adjacency is None else sp.csr_matrix(adjacency, dtype=float)
        if A.shape != (n, n):
            raise ValueError("adjacency must be M x M")
        S = masked_cosine_knn(X, M, self.knn, self.min_shared_dims)
        GA = (self.mu * S + (1.0 - self.mu) * A).tocsr()
        lap("similarity_s")
        lam = float(self.lam) if self.use_self_expression else 0.0
        if lam > 0:
            C = self_expression(X, GA, self.alpha, self.se_iters)
            Sc = ((C + C.T) * 0.5).tocsr()
            if Sc.nnz and S.nnz:
                Sc = Sc * (S.data.mean() / Sc.data.mean())
        else:
            C = sp.csr_matrix((n, n))
            Sc = sp.csr_matrix((n, n))
        GR = (lam * Sc + (1.0 - lam) * S).tocsr()
        GR.eliminate_zeros()
        lap("self_expression_s")
        # confidence: how many relations see an edge
        Wc = self._confidence(GR, [A, S, Sc])
        # embedding
        if self.use_embedding:
            hist: list[float] = []
            GE = cap_degree(GR, int(self.gaae_max_degree))   # the encoder's attention / reconstruction graph
            model, H1, Z = train_gaae(X, GE, Wc, self.hidden_dim, self.embed_dim, self.gaae_epochs, self.gaae_lr,
                                      self.neg_ratio, self.w_zero, seed, self.gaae_layers, self.gaae_tol, hist)
            self.gaae_epochs_run_ = len(hist)
            self.gaae_loss_ = hist
            GZ = topk_cosine(Z, self.embed_knn)
            G = (self.embed_mix * GZ + (1.0 - self.embed_mix) * GR).tocsr()
            init_feats = Z / np.maximum(np.linalg.norm(Z, axis=1, keepdims=True), 1e-12)
        else:
            model, H1, Z, GZ = None, None, None, None
            G = GR
            init_feats = X
        lap("embedding_s")
        if self.temporal_weight > 0 and A.nnz:
            G = (G + self.temporal_weight * A).tocsr()   # the temporal backbone into the factorised graph
        Gn, deg = degree_normalise(G)
        Gc = sp.coo_matrix(Gn)
        if self.use_confidence:
            Wfull = self._confidence(Gn, [A, S, Sc] + ([GZ] if GZ is not None else []))
            Om = np.asarray(sp.csr_matrix(Wfull)[Gc.row, Gc.col]).ravel() ** 2
            w0 = float(self.w_zero) ** 2
        else:
            Om, w0 = np.ones(Gc.nnz), 1.0
        # NMF: restart 0 from k-means on the embedding (or X), the others random
        best = None
        scale = np.sqrt(max(float(Gc.data.mean()) if Gc.nnz else 1.0, 1e-9))
        for r in range(max(1, int(self.nmf_restarts))):
            if r == 0:
                lab0 = kmeans(init_feats, K, n_init=3, seed=seed)[0]
                U0 = np.full((n, K), 0.1) + np.eye(K)[lab0]
                U0 *= scale * np.sqrt(max(Gc.nnz / max(n, 1), 1.0)) / np.sqrt(max(np.bincount(lab0, minlength=K).mean(), 1.0))
            else:
                U0 = None
            U, obj, it = wsnmf(Gc, Om, K, w0, self.nmf_iters, self.nmf_tol, U0=U0, seed=seed + r)
            if best is None or obj < best[1]:
                best = (U, obj, it, r)
        U, obj, it, r = best
        lap("nmf_s")
        self.timings_ = tm
        self.X_fit_, self.mask_fit_ = X, M
        self.S_, self.A_, self.G_A_, self.C_, self.S_c_, self.G_R_ = S, A, GA, C, Sc, GR
        self.G_Z_, self.G_ = GZ, Gn
        self.degree_ = deg
        self.W_ = Wc
        self.omega_ = Om
        self.w_zero_eff_ = w0
        self.model_, self.hidden_, self.embedding_ = model, H1, Z
        self.U_ = U
        self.objective_, self.n_iter_, self.best_restart_ = obj, it, r
        self.labels_ = U.argmax(axis=1)
        self.n_features_in_ = X.shape[1]
        return self

    def _confidence(self, G: sp.csr_matrix, relations: list[sp.spmatrix]) -> sp.csr_matrix:
        """W on G's support: w_edge + w_agree x (relations containing the edge - 1), >= w_edge."""
        if not self.use_confidence:
            out = sp.csr_matrix(G, copy=True)
            out.data[:] = 1.0
            return out
        P = sp.csr_matrix(G, copy=True)
        P.data[:] = 0.0
        pat = sp.csr_matrix(G, copy=True)
        pat.data[:] = 1.0
        for R in relations:
            if R is None or R.nnz == 0:
                continue
            Rb = sp.csr_matrix(R, copy=True)
            Rb.data[:] = 1.0
            Rb.eliminate_zeros()
            P = P + pat.multiply(Rb)
        P = P.tocsr()
        cnt = np.asarray(P[sp.coo_matrix(G).row, sp.coo_matrix(G).col]).ravel()
        Gc = sp.coo_matrix(G)
        w = self.w_edge + self.w_agree * np.maximum(cnt - 1.0, 0.0)
        return sp.csr_matrix((w, (Gc.row, Gc.col)), shape=G.shape)

    def fit_predict(self, X: np.ndarray, y: Any = None, **kw: Any) -> np.ndarray:
        return self.fit(X, y, **kw).labels_

    # ------------------------------------------------------------------ out of sample
    def _check(self) -> None:
        if not hasattr(self, "U_"):
            raise RuntimeError("WSBGC is not fitted")

    def transform(self, X: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Non-negative memberships (rows of U) of new events."""
        self._check()
        Xq = np.asarray(X, float)
        Mq = self._mask(Xq, mask)
        Xr, Mr = self.X_fit_, self.mask_fit_
        Sq = masked_cosine_to(Xq, Mq, Xr, Mr, self.knn, self.min_shared_dims)
        lam = float(self.lam) if self.use_self_expression else 0.0
        rows = Sq.copy()
        if lam > 0 and Sq.nnz:
            Gq = (self.mu * Sq).tocsr()   # new events have no temporal neighbours in the training set
            D = max(int(np.diff(Gq.indptr).max()), 1)
            nb = np.full((Gq.shape[0], D), -1, np.int64)
            for i in range(Gq.shape[0]):
                c = Gq.indices[Gq.indptr[i]:Gq.indptr[i + 1]]
                nb[i, :c.size] = c
            valid = nb >= 0
            c = solve_columns(Xq, Xr[np.maximum(nb, 0)], valid, penalties(Gq, nb, valid, self.alpha), self.se_iters)
            rr = np.repeat(np.arange(nb.shape[0]), D).reshape(nb.shape)
            keep = valid & (c > 1e-8)
            Cq = sp.csr_matrix((c[keep], (rr[keep], nb[keep])), shape=Sq.shape) * 0.5
            if self.S_c_.nnz and Cq.nnz:
                Cq = Cq * (self.S_.data.mean() / self.S_c_.data.mean())
            rows = (lam * Cq + (1.0 - lam) * Sq).tocsr()
        if self.use_embedding:
            Zq = encode_new(self.model_, Xq, Xr, self.hidden_, cap_degree(rows, int(getattr(self, "gaae_max_degree", 0)), False))
            ones = np.ones_like(self.embedding_, bool)
            Zg = masked_cosine_to(Zq, np.ones_like(Zq, bool), self.embedding_, ones, self.embed_knn, 1)
            rows = (self.embed_mix * Zg + (1.0 - self.embed_mix) * rows).tocsr()
        dq = np.asarray(rows.sum(axis=1)).ravel()
        inv_r = 1.0 / np.sqrt(np.maximum(self.degree_, 1e-12))
        gn = sp.diags(1.0 / np.sqrt(np.maximum(dq, 1e-12))) @ rows @ sp.diags(inv_r)
        gn = sp.csr_matrix(gn)
        if self.use_confidence:
            om = gn.copy()
            om.data[:] = float(self.w_edge) ** 2
        else:
            om = gn.copy()
            om.data[:] = 1.0
        U = project_rows(gn, om, self.U_, self.w_zero_eff_)
        return U

    def predict_proba(self, X: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        U = self.transform(X, mask)
        s = U.sum(axis=1, keepdims=True)
        return np.where(s > 0, U / np.where(s > 0, s, 1.0), 1.0 / U.shape[1])

    def predict(self, X: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        return self.transform(X, mask).argmax(axis=1)

    @property
    def memberships_(self) -> np.ndarray:
        self._check()
        s = self.U_.sum(axis=1, keepdims=True)
        return np.where(s > 0, self.U_ / np.where(s > 0, s, 1.0), 1.0 / self.U_.shape[1])
