"""``np.median`` and ``np.percentile`` of a 1-D array: the same value, bit for bit, at a
fraction of the cost.

Why: on the few thousand values the per-frame signals take a median or percentile of,
NumPy's generic machinery (axis handling, ``_ureduce``, index arrays) costs 70-90 us a
call against 10 us for the partition itself; the tracker and the event parser take about
ten a frame.  These do the same partition and NumPy's own arithmetic ("linear" method:
virtual index (n - 1) q in the array's float type, ``_lerp``'s two branches; the median
is the mean of the middle one or two values in the array's type), so every result is
identical to NumPy's (tests/test_events_speed.py checks that on random and NaN data).
Empty arrays go to NumPy (its NaN and warning).
"""
from __future__ import annotations

import numpy as np

__all__ = ["median", "percentile", "channel_max", "channel_min"]


def median(a: np.ndarray):
    """np.median(a) of a 1-D float or integer array."""
    a = np.asarray(a)
    n = a.size
    if n == 0 or a.ndim != 1 or a.dtype.kind not in "fiu":
        return np.median(a)
    h = n // 2
    fl = a.dtype.kind == "f"
    kth = [h] if n % 2 else [h - 1, h]
    if fl:
        kth.append(n - 1)         # NaNs sort to the end: the last value tells
    part = np.partition(a, kth)
    if fl and np.isnan(part[-1]):
        return part[-1]
    if n % 2:
        return part[h] if fl else np.float64(part[h])
    if fl:
        return (part[h - 1] + part[h]) / 2
    return (np.float64(part[h - 1]) + np.float64(part[h])) / 2


def percentile(a: np.ndarray, q: float):
    """np.percentile(a, q) (method "linear") of a 1-D float or integer array, scalar q."""
    a = np.asarray(a)
    n = a.size
    if n == 0 or a.ndim != 1 or a.dtype.kind not in "fiu" or not 0 <= q <= 100:
        return np.percentile(a, q)
    fl = a.dtype.kind == "f"
    qq = np.true_divide(q, a.dtype.type(100) if fl else 100)
    vi = (n - 1) * qq
    if vi >= n - 1:
        i0 = i1 = n - 1
    else:
        i0 = int(np.floor(vi))
        i1 = i0 + 1
    gamma = vi - np.floor(vi) if vi < n - 1 else vi - vi.dtype.type(-1)
    kth = sorted({i0, i1, n - 1} if fl else {i0, i1})
    part = np.partition(a, kth)
    if fl and np.isnan(part[-1]):
        return part[-1]
    lo, hi = part[i0], part[i1]
    diff = hi - lo
    if gamma >= 0.5:
        return hi - diff * (1 - gamma)
    return lo + diff * gamma


def channel_max(a: np.ndarray) -> np.ndarray:
    """a.max(axis=-1) of an ... x 3 array, as two elementwise maxima (the same values; a
    reduction over a 3-long last axis is about 20 times slower)."""
    return np.maximum(np.maximum(a[..., 0], a[..., 1]), a[..., 2])


def channel_min(a: np.ndarray) -> np.ndarray:
    """a.min(axis=-1) of an ... x 3 array (see channel_max)."""
    return np.minimum(np.minimum(a[..., 0], a[..., 1]), a[..., 2])
