"""Non-negative sparse self-expression min_C>=0 ||X - XC||^2 + alpha ||C||_1 on a sparse support.

The paper's problem (Eq. selfexpress) over all M x M coefficients is a dense M x M
solve.  Here each event j is expressed only by its neighbours in the boosted graph
G_A (its top-k attribute neighbours and its temporal neighbours), which is where the
non-zero coefficients of a sparse subspace solution live anyway.  The problem then
separates per column: min_{c>=0} ||x_j - X_N c||^2 + alpha 1'c, a D-dimensional
non-negative lasso, solved for all columns at once by FISTA (projected, the l1 term
is linear on c >= 0).  Cost O(M D d) per iteration, memory O(M D d).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["padded_neighbours", "solve_columns", "self_expression"]


def padded_neighbours(G: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour indices per row padded to the max degree (-1 = none) and their mask."""
    G = G.tocsr()
    deg = np.diff(G.indptr)
    D = int(deg.max()) if deg.size else 0
    nb = np.full((G.shape[0], max(D, 1)), -1, dtype=np.int64)
    for i in range(G.shape[0]):
        c = G.indices[G.indptr[i]:G.indptr[i + 1]]
        nb[i, :c.size] = c
    return nb, nb >= 0


def solve_columns(Xq: np.ndarray, XN: np.ndarray, valid: np.ndarray, alpha: float | np.ndarray, iters: int
                  ) -> np.ndarray:
    """FISTA for min_{c>=0} 0.5 ||x - XN^T c||^2 + sum alpha_i c_i, batched.

    Xq: n x d targets; XN: n x D x d neighbour attributes; valid: n x D; alpha: a
    scalar or n x D per-coefficient penalties.
    """
    XN = np.where(valid[..., None], XN, 0.0).astype(np.float64)
    x = Xq.astype(np.float64)
    L = np.maximum((XN * XN).sum(axis=(1, 2)), 1e-9)[:, None]   # Frobenius bound of the Lipschitz constant
    c = np.zeros(XN.shape[:2])
    y, tk = c.copy(), 1.0
    for _ in range(int(iters)):
        r = np.einsum("nd,ndk->nk", y, XN) - x
        g = np.einsum("ndk,nk->nd", XN, r) + alpha
        c_new = np.maximum(y - g / L, 0.0) * valid
        t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * tk * tk))
        y = c_new + ((tk - 1.0) / t_new) * (c_new - c)
        c, tk = c_new, t_new
    return c


def penalties(support: sp.csr_matrix, nb: np.ndarray, valid: np.ndarray, alpha: float, floor: float = 0.1
              ) -> np.ndarray:
    """alpha (1 + floor - G_A_ij): an edge the boosted graph rates highly costs less to use."""
    G = sp.csr_matrix(support)
    g = np.zeros(nb.shape)
    for i in range(nb.shape[0]):
        a, b = G.indptr[i], G.indptr[i + 1]
        g[i, :b - a] = G.data[a:b]
    return alpha * (1.0 + floor - np.clip(g, 0.0, 1.0)) * valid


def self_expression(X: np.ndarray, support: sp.csr_matrix, alpha: float = 0.05, iters: int = 200,
                    block: int = 4096) -> sp.csr_matrix:
    """C (M x M sparse, C_ij = weight of event i in expressing event j) on ``support``'s pattern,
    with the l1 weight of each coefficient lowered where ``support`` (G_A) is strong."""
    X = np.asarray(X, float)
    n = X.shape[0]
    nb, valid = padded_neighbours(support)
    pen = penalties(support, nb, valid, alpha)
    rows, cols, vals = [], [], []
    for b0 in range(0, n, block):
        b1 = min(n, b0 + block)
        idx = nb[b0:b1]
        XN = X[np.maximum(idx, 0)]
        c = solve_columns(X[b0:b1], XN, valid[b0:b1], pen[b0:b1], iters)
        keep = (c > 1e-8) & valid[b0:b1]
        j = np.repeat(np.arange(b0, b1), idx.shape[1]).reshape(idx.shape)
        rows.append(idx[keep])
        cols.append(j[keep])
        vals.append(c[keep])
    if not rows or sum(r.size for r in rows) == 0:
        return sp.csr_matrix((n, n))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
