"""Cluster quality against reference labels: purity, NMI, intra-cluster variance (Section IV-B)."""
from __future__ import annotations

from collections import Counter
from typing import Sequence

import numpy as np

__all__ = ["purity", "nmi", "intra_cluster_variance", "contingency"]


def contingency(clusters: Sequence, labels: Sequence) -> tuple[list, list, np.ndarray]:
    cs, ls = sorted(set(clusters), key=str), sorted(set(labels), key=str)
    ci = {c: i for i, c in enumerate(cs)}
    li = {lab: i for i, lab in enumerate(ls)}
    T = np.zeros((len(cs), len(ls)), int)
    for c, lab in zip(clusters, labels):
        T[ci[c], li[lab]] += 1
    return cs, ls, T


def purity(clusters: Sequence, labels: Sequence) -> float:
    """Fraction of events whose label is their cluster's majority label."""
    if len(labels) == 0:
        return float("nan")
    _, _, T = contingency(clusters, labels)
    return float(T.max(axis=1).sum() / T.sum())


def _entropy(counts: np.ndarray) -> float:
    p = counts[counts > 0] / counts.sum()
    return float(-(p * np.log(p)).sum())


def nmi(clusters: Sequence, labels: Sequence) -> float:
    """I(C; L) / ((H(C) + H(L)) / 2): the arithmetic normalisation (scikit-learn's default)."""
    if len(labels) == 0:
        return float("nan")
    _, _, T = contingency(clusters, labels)
    n = T.sum()
    pc, pl = T.sum(1), T.sum(0)
    nz = T > 0
    mi = float((T[nz] / n * np.log(T[nz] * n / np.outer(pc, pl)[nz])).sum())
    hc, hl = _entropy(pc), _entropy(pl)
    if hc + hl == 0:
        return 1.0
    return float(max(mi, 0.0) / ((hc + hl) / 2))


def intra_cluster_variance(clusters: Sequence, A: np.ndarray) -> float:
    """Mean over clusters of (1/|C_k|) sum ||a_i - mean_k||^2 (a_i: strategy attributes per event)."""
    clusters = np.asarray(list(clusters))
    A = np.asarray(A, float)
    vals = []
    for c in np.unique(clusters):
        a = A[clusters == c]
        vals.append(float(((a - a.mean(0)) ** 2).sum(1).mean()))
    return float(np.mean(vals)) if vals else float("nan")


def label_counts(labels: Sequence) -> dict:
    return dict(Counter(labels).most_common())
