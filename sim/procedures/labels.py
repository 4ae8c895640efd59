"""Truth labels derived after the run: depth events from the working distance, the expert's response per event.

Why pure functions of traces and sidecar fields: evaluation must be able to relabel an
existing sidecar without re-simulating (scripts/label_truth_responses.py), and the
offline miner re-states the response rule (offline/mining/labels.py, which may not import
sim); tests check both give the same answers.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

RESPONSE_MIN_SHARE = 0.3


def event_responses(events: Sequence[dict], strategies: Sequence[dict],
                    min_share: float = RESPONSE_MIN_SHARE) -> list[dict]:
    """For each truth event, the strategy the expert answered it with (what an annotator writes).

    The expert acts on situations, so its response to an event is what it commanded
    during the event's interval: the time share of every strategy over [t_s, t_e]
    (``response_shares``) and one ``response``:
      contamination -> contamination_withdrawal when the expert withdrew for it;
      visibility    -> visibility_mild_retreat when the expert retreated during it;
      depth         -> the strategy whose dz moved the camera the event's way (advance:
                       dz = +1, retreat: dz = -1) when it holds >= ``min_share`` of the
                       interval, else as interaction (the depth change came from panning);
      interaction   -> the non-hold strategy with the largest share when that share
                       is >= ``min_share``, else stable_hold (the expert held while the
                       tool worked).
    A pure function of the sidecar's own ``events`` and ``strategies``, so an older
    sidecar can be given the same labels (scripts/label_truth_responses.py).
    """
    from sim.expert import STRATEGY_CLUSTER

    iv = [(float(s["t_s"]), float(s["t_e"]), s["strategy"], s.get("direction", [0, 0, 0])) for s in strategies]
    out = []
    for e in events:
        ts, te = float(e["t_s"]), float(e["t_e"])
        dur = max(te - ts, 1e-9)
        share: dict[str, float] = {}
        dz_share: dict[int, dict[str, float]] = {1: {}, -1: {}}
        for a, b, name, d in iv:
            o = min(te, b) - max(ts, a)
            if o <= 0:
                continue
            share[name] = share.get(name, 0.0) + o / dur
            dz = int(d[2]) if len(d) > 2 else 0
            if dz:
                dz_share[dz][name] = dz_share[dz].get(name, 0.0) + o / dur
        moving = {k: v for k, v in share.items() if k != "stable_hold"}
        best = max(moving.items(), key=lambda kv: (kv[1], kv[0]), default=("stable_hold", 0.0))
        kind = e.get("type")
        if kind == "contamination":
            resp = "contamination_withdrawal" if share.get("contamination_withdrawal", 0) > 0 else "stable_hold"
        elif kind == "visibility":
            resp = "visibility_mild_retreat" if share.get("visibility_mild_retreat", 0) > 0 else "stable_hold"
        else:
            resp = best[0] if best[1] >= min_share else "stable_hold"
            if kind == "depth":
                want = 1 if e.get("subtype") == "advance" else -1
                dzb = max(dz_share[want].items(), key=lambda kv: (kv[1], kv[0]), default=("", 0.0))
                if dzb[1] >= min_share:
                    resp = dzb[0]
        out.append({**e, "response": resp, "response_cluster": STRATEGY_CLUSTER[resp],
                    "response_shares": {k: round(v, 3) for k, v in sorted(share.items(), key=lambda kv: -kv[1])}})
    return out


def depth_events(t: np.ndarray, z: np.ndarray, rel_min: float = 0.08, t_min: float = 0.6,
                 cutoff_hz: float = 2.5) -> list[dict]:
    """Advance / retreat intervals of the true working distance.

    z is low-passed (Butterworth, ``cutoff_hz``, zero phase); an event is a maximal
    interval where the filtered z moves monotonically (speed above 1 % of median(z)
    per second, gaps up to 0.3 s bridged) whose net change is at least ``rel_min`` x
    median(z) and which lasts at least ``t_min``.
    """
    from scipy.signal import butter, filtfilt

    ok = np.isfinite(z)
    if ok.sum() < 10:
        return []
    zi = np.interp(t, t[ok], z[ok])
    fs = 1.0 / float(np.median(np.diff(t)))
    bb, aa = butter(2, min(cutoff_hz / (0.5 * fs), 0.95))
    zf = filtfilt(bb, aa, zi) if len(zi) > 12 else zi
    med = float(np.median(zi))
    v = np.gradient(zf, t)
    sgn = np.where(v > 0.01 * med, 1, np.where(v < -0.01 * med, -1, 0))
    out = []
    i, n = 0, len(t)
    while i < n:
        if sgn[i] == 0:
            i += 1
            continue
        s, j = sgn[i], i
        while True:
            k = j + 1
            while k < n and sgn[k] == s:
                k += 1
            # bridge a short gap of zeros followed by the same sign
            g = k
            while g < n and sgn[g] == 0 and t[g] - t[k - 1] <= 0.3:
                g += 1
            if g < n and sgn[g] == s and g > k:
                j = g
                continue
            j = k - 1
            break
        dz = zf[j] - zf[i]
        if abs(dz) >= rel_min * med and t[j] - t[i] >= t_min:
            out.append({"type": "depth", "subtype": "advance" if dz < 0 else "retreat", "t_s": round(float(t[i]), 3),
                        "t_e": round(float(t[j]), 3), "dz_mm": round(1e3 * float(dz), 2),
                        "rel": round(float(dz) / med, 4)})
        i = j + 1
    return out
