"""Depth-change events (paper, Section III-A "Depth Change Events").

Input: the filtered working-distance signal as log z~(t) (signals.py: relative
log-scale from the flow, low-passed at 2.5 Hz).  Working on log z makes the rate
threshold scale-free: d log z~ / dt is the relative speed along the optical axis
(1/s).  An event is a maximal interval where |d log z~/dt| > tau_z with one sign
(hysteresis: the interval extends while the rate stays beyond tau_z_exit, which
recovers the slow start and end of a smooth approach), bridged over same-sign gaps
up to ``bridge_s``, of duration >= T_min, whose cumulative change
|z~(t_e) - z~(t_s)| exceeds Delta_min = 0.08 median(z~) (paper).
Subtype: "advance" (z~ decreasing) or "retreat" (increasing).
"""
from __future__ import annotations

import numpy as np

from .intervals import bridge, hysteresis, keep_min_duration, run_times, runs
from .params import DepthParams

__all__ = ["detect_depth"]


def detect_depth(t: np.ndarray, logz: np.ndarray, p: DepthParams | None = None
                 ) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, "advance" | "retreat")], in time order."""
    p = p or DepthParams()
    t = np.asarray(t, float)
    lz = np.asarray(logz, float)
    if t.size < 3:
        return []
    rate = np.gradient(lz, t)
    z = np.exp(lz)
    delta_min = p.delta_min_frac * float(np.median(z))
    out = []
    for sign, name in ((-1.0, "advance"), (1.0, "retreat")):
        m = hysteresis(sign * rate, p.tau_z, p.tau_z_exit)
        rs = keep_min_duration(bridge(runs(m), t, p.bridge_s), t, p.t_min_s)
        for r in rs:
            a, b = run_times(r, t)
            dz = float(np.interp(b, t, z) - np.interp(a, t, z))
            if abs(dz) > delta_min and np.sign(dz) == sign:
                out.append((a, b, name))
    out.sort()
    return out
