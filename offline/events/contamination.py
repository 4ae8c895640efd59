"""Lens-contamination events (paper, "Lens contamination").

S_cont(t) is view_quality's (ViewQualityMonitor: degraded map B_t, persistence over
K_w = 0.8 s, cells with persistence >= tau_persist = 0.9, fraction of the field of
view).  An event is an interval with S_cont >= tau_cont = 0.12 (hysteresis: until
S_cont < tau_cont_exit), bridged over ``bridge_s``, lasting >= T_min.  The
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


def link_withdrawals(events: list[tuple[float, float, str]], withdrawals: list[tuple[float, float]],
                     p: ContaminationParams | None = None) -> list[tuple[float, float, str]]:
    """Contamination events with their cleaning: an S_cont event followed (within ``link_s``)
    by a withdrawal lasts until the view is restored (end of the dark stretch); a withdrawal
    without one is a cleaning event of its own (``withdrawal_is_event``); S_cont events that
    no withdrawal follows are kept unless ``require_withdrawal``."""
    p = p or ContaminationParams()
    out = []
    used = set()
    for a, b in withdrawals:
        linked = [k for k, (s, e, _) in enumerate(events)
                  if k not in used and e <= b + 1e-9 and e >= a - p.link_s and s < a]
        if linked:
            used.update(linked)
            out.append((min(events[k][0] for k in linked), b, "lens+cleaning"))
        elif p.withdrawal_is_event:
            out.append((a, b, "cleaning"))
    for k, ev in enumerate(events):
        if k in used:
            continue
        if any(a - 1e-9 <= ev[0] <= b + 1e-9 for a, b in withdrawals):
            continue                      # inside the dark stretch: the withdrawal says it all
        if not p.require_withdrawal:
            out.append(ev)
    out.sort()
    return out
