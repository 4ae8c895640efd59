"""Lens-contamination events (paper, "Lens contamination").

S_cont(t) is view_quality's (ViewQualityMonitor: the share of the field of view
persistently degraded, from its motion and change channels; the same function the
online supervisor runs).  An event is an interval with S_cont >= tau_cont (0.12,
view_quality's withdrawal threshold; hysteresis: until S_cont < tau_cont_exit),
bridged over ``bridge_s``, lasting >= T_min.  The
persistence window is causal: a blob that appears at t_a is flagged once it has
filled tau_persist of the window (t_a + tau_persist K_w) and released once it stops
filling it (t_b + (1 - tau_persist) K_w).  Offline both lags are known, so
``onset_lag_correction`` moves t_s back and t_e back by them.
"""
from __future__ import annotations

import numpy as np

from lapcam_nodes.core.view_quality import ViewQualityParams

from .intervals import bridge, hysteresis, keep_min_duration, run_times, runs
from .params import ContaminationParams

__all__ = ["detect_contamination", "contamination_mask", "detect_withdrawals", "link_withdrawals"]


def contamination_mask(s_cont: np.ndarray, vq: ViewQualityParams,
                       p: ContaminationParams | None = None) -> np.ndarray:
    p = p or ContaminationParams()
    s = np.nan_to_num(np.asarray(s_cont, float), nan=0.0)
    enter = vq.tau_cont - 1e-12                  # ">= tau_cont" as "> tau_cont - tiny"
    exit_ = (vq.tau_cont_exit - 1e-12) if p.use_exit_threshold else enter
    return hysteresis(s, enter, exit_)


def detect_contamination(t: np.ndarray, s_cont: np.ndarray, vq: ViewQualityParams | None = None,
                         p: ContaminationParams | None = None) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, "lens")]."""
    vq = vq or ViewQualityParams()
    p = p or ContaminationParams()
    t = np.asarray(t, float)
    if t.size < 2:
        return []
    m = contamination_mask(s_cont, vq, p)
    rs = keep_min_duration(bridge(runs(m), t, p.bridge_s), t, p.t_min_s)
    out = []
    for r in rs:
        a, b = run_times(r, t)
        if p.onset_lag_correction:
            a = max(float(t[0]), a - vq.tau_persist * vq.persist_window_s)
            b = max(a, b - (1.0 - vq.tau_persist) * vq.persist_window_s)
        out.append((a, b, "lens"))
    return out


def detect_withdrawals(t: np.ndarray, brightness: np.ndarray, p: ContaminationParams | None = None
                       ) -> list[tuple[float, float]]:
    """Dark stretches (the scope pulled out for cleaning): brightness below ``dark_rel`` x the
    clear-view brightness (median of the lit frames over a centred window) for at least
    ``min_withdrawal_s``."""
    from .visibility import rolling_reference

    p = p or ContaminationParams()
    t = np.asarray(t, float)
    b = np.asarray(brightness, float)
    if t.size < 2 or b.size != t.size:
        return []
    lit = b > 20.0
    ref = rolling_reference(t, b, p.dark_ref_window_s, 50.0, lit)
    if not np.isfinite(ref).any():
        return []
    dark = b < p.dark_rel * np.nan_to_num(ref, nan=np.inf)
    rs = keep_min_duration(bridge(runs(dark), t, 0.3), t, p.min_withdrawal_s)
    return [run_times(r, t) for r in rs]


def withdrawal_onset(t: np.ndarray, dlogz_dt: np.ndarray, a: float, p: ContaminationParams) -> float:
    """Start of the backing-out motion that ends in the dark stretch starting at ``a``."""
    t = np.asarray(t, float)
    i = int(np.searchsorted(t, a))
    i = min(max(i, 0), t.size - 1)
    j = i
    gap = 0.0
    while j > 0:
        if dlogz_dt[j - 1] > p.retreat_rate:
            gap = 0.0
        else:
            gap += t[j] - t[j - 1]
            if gap > 0.3:
                break
        j -= 1
    # j is where the gap began; the motion started at the first retreating frame after it
    k = j
    while k < i and dlogz_dt[k] <= p.retreat_rate:
        k += 1
    return float(t[k]) - p.reaction_s if k < i else a - p.reaction_s


def link_withdrawals(events: list[tuple[float, float, str]], withdrawals: list[tuple[float, float]],
                     p: ContaminationParams | None = None, t: np.ndarray | None = None,
                     dlogz_dt: np.ndarray | None = None, sat_rel: np.ndarray | None = None
                     ) -> list[tuple[float, float, str]]:
    """Contamination events with their cleaning: an S_cont event followed (within ``link_s``)
    by a withdrawal lasts until the view is restored (end of the dark stretch); a withdrawal
    without one is a cleaning event of its own (``withdrawal_is_event``); S_cont events that
    no withdrawal follows are kept unless ``require_withdrawal``.  With ``t`` and
    ``dlogz_dt`` the start of a linked event is at the latest the start of the backing-out
    motion minus the expert's reaction time ``reaction_s`` (the splatter had to come first;
    S_cont, gated on a moving view, often rises only once the camera moves).  An S_cont
    event that starts inside a withdrawal or its fade-in (``fade_margin_s``) is the fade, and
    one without a withdrawal during which the image is desaturated (median ``sat_rel`` below
    ``haze_veto_sat``: a dense smoke plume is smooth and persistent too) is smoke."""
    p = p or ContaminationParams()
    out = []
    used = set()
    for a, b in withdrawals:
        onset = withdrawal_onset(t, dlogz_dt, a, p) if t is not None and dlogz_dt is not None else a
        onset = min(onset, a)
        lo = onset - p.link_s
        linked = [k for k, (s, e, _) in enumerate(events) if k not in used and e >= lo and s < a]
        if linked:
            used.update(linked)
            start = max(lo, min(events[k][0] for k in linked))
            out.append((min(onset, start), b, "lens+cleaning"))
        elif p.withdrawal_is_event:
            out.append((onset, b, "cleaning"))
    for k, ev in enumerate(events):
        if k in used:
            continue
        if any(a - 1e-9 <= ev[0] <= b + p.fade_margin_s + 1e-9 for a, b in withdrawals):
            continue                      # inside the dark stretch or its fade-in
        if sat_rel is not None and t is not None:
            sel = (t >= ev[0] - 1e-9) & (t <= ev[1] + 1e-9)
            if sel.any() and float(np.nanmedian(sat_rel[sel])) < p.haze_veto_sat:
                continue                      # a desaturating veil: smoke
        if not p.require_withdrawal:
            out.append(ev)
    out.sort()
    return out
