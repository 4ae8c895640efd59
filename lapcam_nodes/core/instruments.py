"""Up to two instruments with stable identities ("left", "right") from the tip tracker's
per-frame candidates, and the framing target the controller derives from them.

Why identities come from the entry point: instruments enter the view through their own
trocar ports, so where a shaft crosses the field's border moves little while the tips
wander, meet and cross. A candidate is matched to a track by its tip distance to the
track's predicted tip plus its entry-point distance (the assignment of least total cost,
within a gate); an identity is given once, at a track's birth, by the side its shaft enters
from (or the one still free), and is kept through crossings and occlusions up to
``lost_s``; an instrument that leaves for longer is a new track when it comes back.

ROS-free: the tracker node publishes the result, the controller frames with it
(`framing_target`), and the offline parser can call the same class.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

IDS = ("left", "right")
FRAMING_MODES = ("primary", "midpoint", "fit")


@dataclass
class InstrumentParams:
    gate_px: float = 80.0          # a candidate costing more than this from a track is not it
    entry_weight: float = 1.0      # cost = |tip - predicted tip| + entry_weight * |entry - entry|
    acquire_count: int = 2         # consecutive matched frames before a track is reported
    lost_s: float = 0.5            # an unseen track survives this long (occlusions, crossings)
    velocity_tau_s: float = 0.2    # smoothing of the tip velocity used for the prediction
    max_predict_s: float = 0.2     # the prediction extrapolates at most this far
    min_confidence: float = 0.3    # candidates below are ignored

    def __post_init__(self):
        if self.gate_px <= 0 or self.lost_s < 0 or self.acquire_count < 1 or self.entry_weight < 0:
            raise ValueError("gate_px > 0, lost_s >= 0, acquire_count >= 1 and entry_weight >= 0 required")


@dataclass
class Instrument:
    """One identified instrument as last seen (pixel coordinates of the input image)."""

    id: str
    visible: bool                   # matched in the latest frame
    u: float
    v: float
    confidence: float
    entry_uv: tuple[float, float] | None = None
    axis: tuple[float, float] | None = None
    last_seen: float = 0.0          # s, time of the frame that matched it


@dataclass
class _Track:
    inst: Instrument
    hits: int = 1
    vel: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def predict(self, t: float, max_dt: float) -> np.ndarray:
        dt = min(max(t - self.inst.last_seen, 0.0), max_dt)
        return np.array([self.inst.u, self.inst.v]) + dt * self.vel


class InstrumentTracker:
    """Feed every frame's candidates (objects with ``visible``, ``u``, ``v``, ``confidence``,
    ``entry_uv``, ``axis``: the tip tracker's TipDetection) in time order."""

    def __init__(self, params: InstrumentParams | None = None) -> None:
        self.p = params or InstrumentParams()
        self.tracks: list[_Track] = []
        self.t_last: float | None = None

    def reset(self) -> None:
        self.tracks, self.t_last = [], None

    def _cost(self, tr: _Track, c, t: float) -> float:
        pu, pv = tr.predict(t, self.p.max_predict_s)
        cost = math.hypot(c.u - pu, c.v - pv)
        if tr.inst.entry_uv is not None and c.entry_uv is not None:
            cost += self.p.entry_weight * math.hypot(c.entry_uv[0] - tr.inst.entry_uv[0],
                                                     c.entry_uv[1] - tr.inst.entry_uv[1])
        return cost

    def update(self, t: float, candidates: Sequence, width: int) -> list[Instrument]:
        """The reported instruments after the frame at time ``t`` (s) of ``width`` px."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"frame time must be finite, got {t}")
        if self.t_last is not None and t <= self.t_last:
            self.reset()                  # time went back (a looping bag): identities start afresh
        self.t_last = t
        p = self.p
        cands = [c for c in candidates if c.visible and c.confidence >= p.min_confidence
                 and math.isfinite(c.u) and math.isfinite(c.v)]
        self.tracks = [tr for tr in self.tracks if t - tr.inst.last_seen <= p.lost_s]
        for tr in self.tracks:
            tr.inst.visible = False
        # the assignment of least total cost within the gate (at most 2 tracks x a few candidates)
        best, best_cost = (), math.inf
        n_t = len(self.tracks)
        for k in range(min(n_t, len(cands)), 0, -1):
            for tr_idx in itertools.combinations(range(n_t), k):
                for c_idx in itertools.permutations(range(len(cands)), k):
                    costs = [self._cost(self.tracks[i], cands[j], t) for i, j in zip(tr_idx, c_idx)]
                    if max(costs) <= p.gate_px and sum(costs) < best_cost:
                        best, best_cost = tuple(zip(tr_idx, c_idx)), sum(costs)
            if best:
                break
        used = set()
        for i, j in best:
            self._match(self.tracks[i], cands[j], t)
            used.add(j)
        free = [i for i in IDS if i not in {tr.inst.id for tr in self.tracks}]
        for j, c in enumerate(cands):       # new tracks, most confident first, while an id is free
            if j in used or not free:
                continue
            side = "left" if (c.entry_uv[0] if c.entry_uv is not None else c.u) < width / 2.0 else "right"
            ident = side if side in free else free[0]
            free.remove(ident)
            self.tracks.append(_Track(Instrument(ident, True, float(c.u), float(c.v), float(c.confidence),
                                                 _pair(c.entry_uv), _pair(c.axis), t)))
        return self.instruments()

    def _match(self, tr: _Track, c, t: float) -> None:
        inst = tr.inst
        dt = t - inst.last_seen
        if dt > 0:
            a = 1.0 - math.exp(-dt / self.p.velocity_tau_s)
            tr.vel = (1 - a) * tr.vel + a * (np.array([c.u - inst.u, c.v - inst.v]) / dt)
        tr.hits += 1
        inst.visible, inst.u, inst.v, inst.confidence = True, float(c.u), float(c.v), float(c.confidence)
        inst.entry_uv = _pair(c.entry_uv) or inst.entry_uv
        inst.axis = _pair(c.axis) or inst.axis
        inst.last_seen = t

    def instruments(self) -> list[Instrument]:
        """Copies of the acquired tracks, in id order (unseen in the latest frame: visible False)."""
        return sorted((dataclasses.replace(tr.inst) for tr in self.tracks if tr.hits >= self.p.acquire_count),
                      key=lambda i: IDS.index(i.id))


def _pair(x) -> tuple[float, float] | None:
    return None if x is None else (float(x[0]), float(x[1]))


@dataclass
class FramingParams:
    mode: str = "primary"          # "primary": the tracked tool; "midpoint": both tips' midpoint;
                                   # "fit": the midpoint, and the depth set so that both fit the view
    fit_spread: float = 0.4        # fit: the tips' spread (fraction of the view) to aim for ...
    fit_band: float = 0.08         # ... within +- this nothing changes the depth
    fit_gain_mm: float = 150.0     # mm of withdrawal per unit of spread error
    fit_max_out_mm: float = 100.0  # the fit withdraws at most this far behind the baseline depth ...
    fit_max_in_mm: float = 0.0     # ... and advances at most this far, only once the view is centred
    by_strategy: tuple[str, ...] = ("",)  # "strategy=mode" entries: the mode while that strategy is in
                                   # force (a fresh predictor command names it); others: ``mode``

    def __post_init__(self):
        if self.mode not in FRAMING_MODES:
            raise ValueError(f"framing mode must be one of {FRAMING_MODES}, not {self.mode!r}")
        if not (0 < self.fit_spread < 1 and 0 <= self.fit_band < self.fit_spread
                and self.fit_max_out_mm >= 0 and self.fit_max_in_mm >= 0):
            raise ValueError("0 < fit_spread < 1, 0 <= fit_band < fit_spread and fit_max_*_mm >= 0 required")
        modes: dict[str, str] = {}
        for entry in self.by_strategy:
            if not entry.strip():
                continue
            name, sep, mode = (x.strip() for x in entry.partition("="))
            if not sep or not name or mode not in FRAMING_MODES:
                raise ValueError(f"framing.by_strategy entry {entry!r}: need 'strategy=mode', "
                                 f"mode one of {FRAMING_MODES}")
            if modes.get(name, mode) != mode:
                raise ValueError(f"framing.by_strategy names {name!r} twice, with different modes")
            modes[name] = mode
        self._modes = modes

    def mode_for(self, strategy: str) -> str:
        """The framing mode while ``strategy`` is in force ("" for none). A mined knowledge base
        numbers repeated names ("stable_hold#2"): the suffix is not part of the name here."""
        if not strategy or not self._modes:
            return self.mode
        return self._modes.get(strategy.split("#", 1)[0].strip(), self.mode)


def framing_target(tips: Sequence[tuple[float, float]], size: tuple[int, int], lam: float, lam_baseline: float,
                   scope_length: float, p: FramingParams, centred: bool = True,
                   mode: str | None = None) -> tuple[np.ndarray, float]:
    """(feature, desired penetration ratio) for the baseline from the usable tips (the primary
    first). Mode "primary", or "midpoint" with fewer than two tips: the first tip at the
    baseline depth; "fit" with one tip follows it at the depth it has (returning to the
    baseline depth there would lose the other instrument for good once it leaves the view).

    The fit's spread is the larger of the tips' horizontal and vertical distance, each as a
    fraction of the view's width or height; a spread above the band withdraws the scope
    (lambda grows: less of the shaft inside) in proportion, at once; one below advances it,
    but only while the view is ``centred`` (advancing pushes an off-centre feature outward,
    against the centring, which the controller's veto would hold on), both within
    ``fit_max_out_mm`` / ``fit_max_in_mm`` of the baseline depth; inside the band it holds.
    ``mode``: this cycle's mode (`FramingParams.mode_for`), else ``p.mode``."""
    mode = p.mode if mode is None else mode
    f = np.array(tips[0], dtype=float)
    if mode == "primary" or len(tips) < 2:
        return f, (lam if mode == "fit" and len(tips) == 1 else lam_baseline)
    (u1, v1), (u2, v2) = tips[0], tips[1]
    f = np.array([(u1 + u2) / 2.0, (v1 + v2) / 2.0])
    if mode == "midpoint":
        return f, lam_baseline
    spread = max(abs(u1 - u2) / size[0], abs(v1 - v2) / size[1])
    err = spread - p.fit_spread
    if abs(err) <= p.fit_band or (err < 0 and not centred):
        lam_d = lam
    else:
        lam_d = lam + p.fit_gain_mm * 1e-3 * (err - math.copysign(p.fit_band, err)) / scope_length
    lo = lam_baseline - p.fit_max_in_mm * 1e-3 / scope_length
    hi = lam_baseline + p.fit_max_out_mm * 1e-3 / scope_length
    return f, min(max(lam_d, lo), hi)
