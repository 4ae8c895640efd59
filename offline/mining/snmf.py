"""Weighted symmetric NMF  min_{U>=0} 1/2 sum_ij Omega_ij (G_ij - (U U')_ij)^2  on a sparse G.

Omega = W . W (the paper writes ||W . (G - UU')||_F^2).  Omega is Omega_ij on the
support of G and a constant ``w_zero`` elsewhere, so every product needed is
sparse:  (Omega . UU') U = w_zero U (U'U) + P U with P_ij = (Omega_ij - w_zero) u_i'u_j
on the support.  Update: the damped multiplicative rule of symmetric NMF (Ding et
al. 2005, beta = 1/2) with the weighted numerator and denominator,
U <- U . (1/2 + 1/2 (Omega . G) U / ((Omega . UU') U)), which keeps U >= 0; stop when
the objective changes by less than ``tol`` (relative) over 10 iterations.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["wsnmf", "objective", "project_rows"]


def _pair_dots(U: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", U[r], U[c])


def objective(G: sp.coo_matrix, Om: np.ndarray, w_zero: float, U: np.ndarray) -> float:
    uu = _pair_dots(U, G.row, G.col)
    UtU = U.T @ U
    full = float((UtU * UtU).sum())          # sum over all (i, j) of (u_i'u_j)^2
    return 0.5 * (float((Om * (G.data - uu) ** 2).sum()) + w_zero * (full - float((uu * uu).sum())))


def wsnmf(G: sp.spmatrix, Om: np.ndarray | None, K: int, w_zero: float = 1.0, iters: int = 300,
          tol: float = 1e-5, U0: np.ndarray | None = None, seed: int = 0) -> tuple[np.ndarray, float, int]:
    """Returns (U, objective, iterations).  ``Om``: weights aligned with ``sp.coo_matrix(G).data``
    (None: all 1, i.e. plain symmetric NMF when w_zero = 1)."""
    G0 = sp.coo_matrix(G)
    n = G0.shape[0]
    Om0 = np.ones(G0.nnz) if Om is None else np.asarray(Om, float)
    G = sp.csr_matrix((G0.data, (G0.row, G0.col)), shape=(n, n))
    G.sort_indices()
    coo = G.tocoo()
    if Om is None:
        Om = np.ones(G.nnz)
    else:   # the weights follow the caller's COO order: carry them into CSR order
        Wm = sp.csr_matrix((Om0, (G0.row, G0.col)), shape=(n, n))
        Om = np.asarray(Wm[coo.row, coo.col]).ravel()
    rng = np.random.default_rng(seed)
    if U0 is None:
        scale = np.sqrt(max(G.data.mean() if G.nnz else 1.0, 1e-6) * max(G.nnz, 1) / max(n * n, 1) / K) * 2
        U = rng.uniform(0, 1, (n, K)) * scale + 1e-6
    else:
        U = np.maximum(np.asarray(U0, float), 1e-6)
    OG = G.copy()
    OG.data = Om * G.data
    # P_ij = (Omega_ij - w_zero) u_i'u_j is zero where Omega equals w_zero (an edge only one
    # relation sees, or no confidence weights): P keeps only the other entries
    sel = np.flatnonzero(np.abs(Om - w_zero) > 1e-12 * max(abs(w_zero), 1.0))
    pr, pc, pw = coo.row[sel], coo.col[sel], (Om - w_zero)[sel]   # CSR order (G's indices are sorted)
    P = sp.csr_matrix((np.ones(sel.size), pc, np.r_[0, np.cumsum(np.bincount(pr, minlength=n))]), shape=(n, n))
    prev = objective(coo, Om, w_zero, U)
    it = 0
    for it in range(1, int(iters) + 1):
        num = OG @ U
        den = w_zero * (U @ (U.T @ U))
        if sel.size:
            P.data = pw * _pair_dots(U, pr, pc)
            den = den + P @ U
        U = U * (0.5 + 0.5 * num / np.maximum(den, 1e-12))
        if it % 10 == 0:
            cur = objective(coo, Om, w_zero, U)
            if abs(prev - cur) <= tol * max(abs(prev), 1e-12):
                prev = cur
                break
            prev = cur
    G = coo
    return U, float(objective(G, Om, w_zero, U)), it


def project_rows(g_rows: sp.csr_matrix, om_rows: sp.csr_matrix, U: np.ndarray, w_zero: float,
                 iters: int = 300) -> np.ndarray:
    """Memberships of new nodes with U fixed: min_{u>=0} 1/2 sum_j Om_j (g_j - u'U_j)^2 per row.

    H = w_zero U'U + sum_supp (Om_j - w_zero) U_j U_j', b = sum_supp Om_j g_j U_j; solved by
    projected gradient (K variables per row)."""
    g_rows, om_rows = sp.csr_matrix(g_rows), sp.csr_matrix(om_rows)
    nq, K = g_rows.shape[0], U.shape[1]
    UtU = U.T @ U
    out = np.zeros((nq, K))
    for i in range(nq):
        a, b = g_rows.indptr[i], g_rows.indptr[i + 1]
        cols, g = g_rows.indices[a:b], g_rows.data[a:b]
        om = np.asarray(om_rows[i, cols].todense()).ravel() if b > a else np.zeros(0)
        Uj = U[cols]
        H = w_zero * UtU + (Uj * (om - w_zero)[:, None]).T @ Uj
        rhs = (Uj * (om * g)[:, None]).sum(axis=0)
        L = max(float(np.linalg.eigvalsh(H).max()), 1e-12)
        u = np.maximum(np.linalg.lstsq(H, rhs, rcond=None)[0], 0.0)
        for _ in range(iters):
            u_new = np.maximum(u - (H @ u - rhs) / L, 0.0)
            if np.abs(u_new - u).max() < 1e-10:
                u = u_new
                break
            u = u_new
        out[i] = u
    return out
