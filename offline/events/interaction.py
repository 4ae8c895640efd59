"""Interaction-driven events (paper, Section III-A "Interaction-Driven Events").

An interaction is declared over a maximal interval where, simultaneously,
(1) tissue response: the score max(S_def, w x non-rigidity) is above tau_def
    (hysteresis: it stays active down to tau_def_exit); S_def is the smoothed
    contrastive deformation, non-rigidity = 1 - the camera-motion fit's inlier fraction
    while a tip is seen (a press close to the scope deforms much of the view, which
    S_def's own reference region then also sees; w = ``nonrigid_weight``),
(2) kinematic intent: the tip speed |p_dot| exceeds tau_p (held for
    ``intent_hold_s`` after the tip slows, so brief stasis inside one manipulation
    does not split it; the grasper-aperture term of the paper is not observable),
(3) sustained engagement: duration >= T_min and cumulative deformation energy
    sum S_def dt > Delta_def (``energy_min``, in ratio x seconds, so it does not
    depend on the frame rate),
after bridging gaps up to ``bridge_s`` (hysteresis-based bridging), and the tip was
seen over at least ``min_visible_frac`` of it.
"""
from __future__ import annotations

import numpy as np

from .intervals import bridge, hysteresis, keep_min_duration, run_times, runs
from .params import InteractionParams

__all__ = ["detect_interaction", "intent_mask", "interaction_score"]


def intent_mask(t: np.ndarray, tip_speed: np.ndarray, tau_p: float, hold_s: float) -> np.ndarray:
    """|p_dot| > tau_p, held for hold_s after each active frame."""
    t = np.asarray(t, float)
    m = np.asarray(tip_speed, float) > tau_p
    if hold_s <= 0 or not m.any():
        return m
    out = m.copy()
    last = -np.inf
    for i in range(len(t)):
        if m[i]:
            last = t[i]
        elif t[i] - last <= hold_s + 1e-9:
            out[i] = True
    return out


def interaction_score(sdef: np.ndarray, nonrigid: np.ndarray | None, tip_seen: np.ndarray,
                      weight: float) -> np.ndarray:
    """max(S_def, w x non-rigidity) where an instrument tip is seen (S_def alone for w = 0)."""
    s = np.nan_to_num(np.asarray(sdef, float), nan=0.0)
    if nonrigid is None or weight <= 0:
        return s
    nr = np.nan_to_num(np.asarray(nonrigid, float), nan=0.0)
    return np.maximum(s, weight * nr * np.asarray(tip_seen, bool))


def detect_interaction(t: np.ndarray, sdef: np.ndarray, tip_speed: np.ndarray,
                       tip_visible: np.ndarray, p: InteractionParams | None = None,
                       nonrigid: np.ndarray | None = None) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, subtype)] of interaction events (subtype "manipulation").

    ``nonrigid``: 1 - inlier fraction of the camera-motion fit per frame (smoothed), used
    with ``p.nonrigid_weight``.
    """
    p = p or InteractionParams()
    t = np.asarray(t, float)
    if t.size < 2:
        return []
    vis = np.asarray(tip_visible, bool)
    s = interaction_score(sdef, nonrigid, vis, p.nonrigid_weight)
    tissue = hysteresis(s, p.tau_def, p.tau_def_exit)
    intent = intent_mask(t, tip_speed, p.tau_p, p.intent_hold_s)
    rs = bridge(runs(tissue & intent), t, p.bridge_s)
    rs = keep_min_duration(rs, t, p.t_min_s)
    dt = np.gradient(t)
    out = []
    for i0, i1 in rs:
        energy = float(np.sum(s[i0:i1] * dt[i0:i1]))
        if energy <= p.energy_min:
            continue
        if float(vis[i0:i1].mean()) < p.min_visible_frac:
            continue
        a, b = run_times((i0, i1), t)
        out.append((a, b, "manipulation"))
    return out
