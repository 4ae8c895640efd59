"""Interval helpers shared by the detectors: runs, hysteresis, bridging, minimum length.

Convention: a run is a half-open frame-index range ``(i0, i1)``; as a time interval
it is ``[t[i0], t[i1 - 1]]`` (first and last active frame), so a rectangular signal
that is active exactly on ``[a, b]`` gives back exactly ``[a, b]``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["runs", "hysteresis", "bridge", "run_times", "keep_min_duration", "tiou"]


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges where ``mask`` is True."""
    m = np.asarray(mask, bool).astype(np.int8)
    if m.size == 0:
        return []
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def hysteresis(x: np.ndarray, enter: float, exit: float, below: bool = False) -> np.ndarray:
    """Two-threshold state: on when x crosses ``enter``, off when it crosses back past ``exit``.

    ``below=False``: on at x > enter, stays on while x > exit (exit <= enter).
    ``below=True``: on at x < enter, stays on while x < exit (exit >= enter).
    NaN samples switch the state off.
    """
    x = np.asarray(x, float)
    if below:
        x = -x
        enter, exit = -enter, -exit
    if exit > enter:
        raise ValueError("hysteresis needs the exit threshold on the inner side of enter")
    on_enter = x > enter
    keep = x > exit
    out = np.zeros(x.shape, bool)
    # vectorised: a 'keep' run is on from its first 'enter' sample onward
    for a, b in runs(keep):
        hits = np.flatnonzero(on_enter[a:b])
        if hits.size:
            out[a + hits[0]:b] = True
    return out


def bridge(rs: list[tuple[int, int]], t: np.ndarray, max_gap_s: float) -> list[tuple[int, int]]:
    """Merge consecutive runs whose gap (first inactive to last inactive frame) is short."""
    if not rs:
        return []
    out = [rs[0]]
    for a, b in rs[1:]:
        pa, pb = out[-1]
        gap = float(t[a] - t[pb - 1])   # time between last active and next active frame
        if gap <= max_gap_s + 1e-9:
            out[-1] = (pa, b)
        else:
            out.append((a, b))
    return out


def run_times(r: tuple[int, int], t: np.ndarray) -> tuple[float, float]:
    return float(t[r[0]]), float(t[r[1] - 1])


def keep_min_duration(rs: list[tuple[int, int]], t: np.ndarray, t_min_s: float) -> list[tuple[int, int]]:
    out = []
    for r in rs:
        a, b = run_times(r, t)
        if b - a >= t_min_s - 1e-9:
            out.append(r)
    return out


def tiou(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Temporal intersection over union of two closed intervals (0 when disjoint)."""
    inter = min(a[1], b[1]) - max(a[0], b[0])
    union = max(a[1], b[1]) - min(a[0], b[0])
    if inter <= 0 or union <= 0:
        return 0.0
    return float(inter / union)
