"""Visibility-degradation events (smoke / fog; paper, "Transient visibility degradation").

F(t) and C(t) come from lapcam_nodes.core.view_quality (the one implementation).
(With ``haze_weight`` w > 0 the score also has a chromatic haze term, below.)
Offline the whole recording is known, so the clear-view references F_ref, C_ref are
the ``ref_percentile`` (90th) of F and C over a *centred* window of ``ref_window_s``
(60 s; the online monitor can only use a trailing one), leaving out frames inside
contamination events, and never across a hard cut (another scene is no reference
for this one: edited footage such as the real test video).  The degradation score is view_quality's
V = sqrt((F / F_ref)(C / C_ref)): under a uniform haze both ratios shrink by the same
factor, so "V < tau" is the paper's "F < tau_F and C < tau_C" with equal relative
thresholds, and less noisy.  V is smoothed by a moving median (``smooth_s``); an
event is an interval with V < ``enter`` (hysteresis: until V > ``exit``), bridged
over ``bridge_s``, lasting >= T_min = 0.6 s (paper).  Subtype "severe" when min V <
``severe``, else "mild".  Smoke veils the texture the parallax fit needs, so an event on
nearly all of whose frames the fit holds is not smoke (``fit_share``), nor one on most of
whose frames it holds and puts the tissue much nearer than usual (``close_rel``): the
scope's light over-lights tissue near the lens, and the view turns pale, flat and
desaturated, as under smoke.
"""
from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import median_filter

from lapcam_nodes.core import view_quality as vq

from .intervals import bridge, hysteresis, keep_min_duration, run_times, runs
from .params import VisibilityParams

__all__ = ["rolling_reference", "visibility_series", "detect_visibility", "visibility_score", "close_view",
           "parallax_held"]


def saturation(img: np.ndarray, dark_level: float = 20.0) -> float:
    """Mean chroma (max - min) / max over the lit pixels of an RGB image (64 px wide copy)."""
    h, w = img.shape[:2]
    s = cv2.resize(img, (max(8, w // 4), max(8, h // 4)), interpolation=cv2.INTER_AREA)
    mx = s.max(axis=2).astype(np.float32)
    mn = s.min(axis=2)
    lit = mx > dark_level
    return float(((mx - mn) / (mx + 1.0))[lit].mean()) if lit.any() else 0.0


def visibility_score(img: np.ndarray, params: vq.ViewQualityParams | None = None,
                     haze_weight: float | None = None) -> float:
    """Stateless visibility of one image: the detector's score with unit references.

    V_vq^(1-w) * Sat^w, V_vq = view_quality.visibility_score (F and C); lower is worse.
    Used to rank images (e.g. a smoky frame against its clear twin).
    """
    w = VisibilityParams().haze_weight if haze_weight is None else float(haze_weight)
    v = vq.visibility_score(img, params)
    if w <= 0:
        return v
    s = saturation(np.ascontiguousarray(img))
    return float(v ** (1.0 - w) * s ** w) if v > 0 and s > 0 else 0.0


def rolling_reference(t: np.ndarray, x: np.ndarray, window_s: float, pct: float,
                      use: np.ndarray | None = None, step_s: float = 0.5,
                      segment: np.ndarray | None = None) -> np.ndarray:
    """Percentile of x over a centred window, evaluated every step_s and interpolated.

    ``segment``: an id per frame (e.g. the cumulative count of hard cuts); the reference
    of a frame then only uses frames of its own segment (another scene is no reference).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if segment is not None:
        seg = np.asarray(segment)
        if seg.size == t.size and seg.size and seg.min() != seg.max():
            out = np.empty(t.size)
            for g in np.unique(seg):
                m = seg == g
                out[m] = rolling_reference(t[m], x[m], window_s, pct,
                                           None if use is None else np.asarray(use, bool)[m], step_s)
            return out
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
                      p: VisibilityParams | None = None, use: np.ndarray | None = None,
                      sat: np.ndarray | None = None, segment: np.ndarray | None = None) -> np.ndarray:
    """Score(t) against the offline references (NaN-free; 0 where F or C is not positive).

    V = view_quality.visibility(F, C, F_ref, C_ref); with ``sat`` and haze_weight w > 0 the
    score is V^(1-w) (Sat / Sat_ref)^w (smoke is a grey-white veil: it desaturates).
    """
    p = p or VisibilityParams()
    f_ref = rolling_reference(t, focus, p.ref_window_s, p.ref_percentile, use, segment=segment)
    c_ref = rolling_reference(t, contrast, p.ref_window_s, p.ref_percentile, use, segment=segment)
    v = np.array([vq.visibility(float(f), float(c), float(fr), float(cr))
                  for f, c, fr, cr in zip(focus, contrast, f_ref, c_ref)])
    w = p.haze_weight
    if sat is None or w <= 0 or len(sat) != len(v):
        return v
    s_ref = rolling_reference(t, sat, p.ref_window_s, p.ref_percentile, use, segment=segment)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.clip(np.nan_to_num(np.asarray(sat, float) / s_ref, nan=0.0), 0.0, None)
    return np.where((v > 0) & (h > 0), v ** (1.0 - w) * h ** w, 0.0)


def parallax_held(par_rho: np.ndarray) -> np.ndarray:
    """Frames on which the parallax fit held (par_rho: its inverse depth, NaN or <= 0 where it failed)."""
    rho = np.asarray(par_rho, float)
    return np.isfinite(rho) & (rho > 0)


def close_view(t: np.ndarray, par_rho: np.ndarray, window_s: float, close_rel: float,
               use: np.ndarray | None = None) -> np.ndarray:
    """Frames whose parallax fit holds and puts the tissue nearer than close_rel x its median
    distance over a centred window."""
    rho = np.asarray(par_rho, float)
    ok = parallax_held(rho)
    if close_rel <= 0 or not ok.any():
        return np.zeros(rho.shape, bool)
    z = np.where(ok, 1.0 / np.where(ok, rho, 1.0), 0.0)
    z_med = rolling_reference(t, z, window_s, 50.0, ok if use is None else ok & np.asarray(use, bool))
    return ok & (z < close_rel * z_med)


def detect_visibility(t: np.ndarray, v: np.ndarray, p: VisibilityParams | None = None,
                      exclude: np.ndarray | None = None, close: np.ndarray | None = None,
                      fit: np.ndarray | None = None) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, "mild" | "severe")] from the visibility series V(t); ``close`` (per frame, from
    `close_view`): an event with >= ``p.close_share`` of its frames close is a close-up, dropped;
    ``fit`` (per frame: the parallax fit held): one with >= ``p.fit_share`` of them is not smoke."""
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
    close = np.asarray(close, bool) if close is not None and p.close_rel > 0 else None
    fit = np.asarray(fit, bool) if fit is not None and p.fit_share > 0 else None
    out = []
    for r in rs:
        if close is not None and close[r[0]:r[1]].mean() >= p.close_share:
            continue
        if fit is not None and fit[r[0]:r[1]].mean() >= p.fit_share:
            continue
        a, b = run_times(r, t)
        vmin = float(np.min(vs[r[0]:r[1]]))
        out.append((a, b, "severe" if vmin < p.severe else "mild"))
    return out
