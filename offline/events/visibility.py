"""Visibility-degradation events (smoke / fog; paper, "Transient visibility degradation").

F(t) and C(t) come from lapcam_nodes.core.view_quality (the one implementation).
Offline the whole recording is known, so the clear-view references F_ref, C_ref are
the ``ref_percentile`` (90th) of F and C over a *centred* window of ``ref_window_s``
(60 s; the online monitor can only use a trailing one), leaving out frames inside
contamination events.  The degradation score is view_quality's
V = sqrt((F / F_ref)(C / C_ref)): under a uniform haze both ratios shrink by the same
factor, so "V < tau" is the paper's "F < tau_F and C < tau_C" with equal relative
thresholds, and less noisy.  V is smoothed by a moving median (``smooth_s``); an
event is an interval with V < ``enter`` (hysteresis: until V > ``exit``), bridged
over ``bridge_s``, lasting >= T_min = 0.6 s (paper).  Subtype "severe" when min V <
``severe``, else "mild".
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter

from lapcam_nodes.core import view_quality as vq

from .intervals import bridge, hysteresis, keep_min_duration, run_times, runs
from .params import VisibilityParams

__all__ = ["rolling_reference", "visibility_series", "detect_visibility", "visibility_score"]


def visibility_score(img: np.ndarray, params: vq.ViewQualityParams | None = None) -> float:
    """Stateless visibility of one image (the detector's score with unit references).

    Lower is worse; used to rank images (e.g. a smoky frame against its clear twin).
    """
    return vq.visibility_score(img, params)


def rolling_reference(t: np.ndarray, x: np.ndarray, window_s: float, pct: float,
                      use: np.ndarray | None = None, step_s: float = 0.5) -> np.ndarray:
    """Percentile of x over a centred window, evaluated every step_s and interpolated."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    ok = np.isfinite(x) & (x > 0)
    if use is not None:
        ok &= np.asarray(use, bool)
    if not ok.any():
        ok = np.isfinite(x) & (x > 0)
    if not ok.any():
        return np.full_like(x, np.nan)
    tg = np.arange(t[0], t[-1] + step_s, step_s)
    ref = np.empty(tg.size)
    tt, xx = t[ok], x[ok]
    half = window_s / 2.0
    for k, c in enumerate(tg):
        lo, hi = np.searchsorted(tt, c - half), np.searchsorted(tt, c + half, side="right")
        ref[k] = np.percentile(xx[lo:hi], pct) if hi > lo else np.nan
    good = np.isfinite(ref)
    return np.interp(t, tg[good], ref[good])


def visibility_series(t: np.ndarray, focus: np.ndarray, contrast: np.ndarray,
                      p: VisibilityParams | None = None, use: np.ndarray | None = None) -> np.ndarray:
    """V(t) against the offline references (NaN-free; 0 where F or C is not positive)."""
    p = p or VisibilityParams()
    f_ref = rolling_reference(t, focus, p.ref_window_s, p.ref_percentile, use)
    c_ref = rolling_reference(t, contrast, p.ref_window_s, p.ref_percentile, use)
    return np.array([vq.visibility(float(f), float(c), float(fr), float(cr))
                     for f, c, fr, cr in zip(focus, contrast, f_ref, c_ref)])


def detect_visibility(t: np.ndarray, v: np.ndarray, p: VisibilityParams | None = None,
                      exclude: np.ndarray | None = None) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, "mild" | "severe")] from the visibility series V(t)."""
    p = p or VisibilityParams()
    t = np.asarray(t, float)
    v = np.asarray(v, float)
    if t.size < 2:
        return []
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(p.smooth_s / dt))) | 1
    vs = median_filter(v, size=k, mode="nearest") if k > 1 else v
    m = hysteresis(vs, p.enter, p.exit, below=True)
    if exclude is not None:
        m &= ~np.asarray(exclude, bool)
    rs = keep_min_duration(bridge(runs(m), t, p.bridge_s), t, p.t_min_s)
    out = []
    for r in rs:
        a, b = run_times(r, t)
        vmin = float(np.min(vs[r[0]:r[1]]))
        out.append((a, b, "severe" if vmin < p.severe else "mild"))
    return out
