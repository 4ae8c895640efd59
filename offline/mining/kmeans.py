"""Small deterministic k-means (k-means++ seeding, Lloyd iterations, restarts).

scikit-learn is not a dependency of the project; this is what the baselines and the
NMF initialisation need, nothing more.
"""
from __future__ import annotations

import numpy as np

__all__ = ["kmeans"]


def kmeans(X: np.ndarray, K: int, n_init: int = 5, iters: int = 100, seed: int = 0
           ) -> tuple[np.ndarray, np.ndarray, float]:
    """Returns (labels, centres, inertia) of the best of ``n_init`` runs."""
    X = np.asarray(X, float)
    n = X.shape[0]
    K = int(min(K, n))
    rng = np.random.default_rng(seed)
    best = (np.zeros(n, int), X[:K].copy(), np.inf)
    x2 = (X * X).sum(1)
    for _ in range(int(n_init)):
        c = [int(rng.integers(n))]
        d2 = ((X - X[c[0]]) ** 2).sum(1)
        for _k in range(1, K):
            p = d2 / d2.sum() if d2.sum() > 0 else np.full(n, 1.0 / n)
            c.append(int(rng.choice(n, p=p)))
            d2 = np.minimum(d2, ((X - X[c[-1]]) ** 2).sum(1))
        C = X[c].copy()
        lab = np.zeros(n, int)
        for _it in range(int(iters)):
            D = x2[:, None] - 2 * X @ C.T + (C * C).sum(1)[None, :]
            new = D.argmin(1)
            if _it > 0 and np.array_equal(new, lab):
                break
            lab = new
            for k in range(K):
                sel = lab == k
                C[k] = X[sel].mean(0) if sel.any() else X[int(rng.integers(n))]
        D = x2[:, None] - 2 * X @ C.T + (C * C).sum(1)[None, :]
        inertia = float(np.maximum(D[np.arange(n), lab], 0).sum())
        if inertia < best[2]:
            best = (lab.copy(), C.copy(), inertia)
    return best
