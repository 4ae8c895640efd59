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

__all__ = ["detect_contamination", "contamination_mask"]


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
