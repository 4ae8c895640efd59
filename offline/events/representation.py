"""Event representation e_k = (type, t_s, t_e, x_k) and its normalisation (Section III-A).

x_k = [x_state || x_action] with a fixed layout (``FEATURE_NAMES``), masked per type
(``TYPE_GROUPS``: a dimension that does not apply to a type is 0 in x_k and 0 in its
mask):

state
- kinematic & activity (``kin``): mean / peak / variance of the tip speed |p_dot|,
  mean / peak of its acceleration (the paper's grasper actuation |theta_dot| is not
  observable with the classical tracker and is replaced by the acceleration), and the
  fraction of the interval with the tip visible;
- biomechanical response (``bio``): mean / peak / variance of S_def and its energy
  sum S_def dt;
- optical navigation (``nav``): direction (-1 advance, +1 retreat), |Delta log z~|
  and the mean axial rate d log z~ / dt;
- visual integrity (``vis``): 10/50/90 % quantiles of F / F_ref and C / C_ref, min V,
  50/90 % quantiles and max of S_cont;
- ``time``: duration (s);
action (``act``, Appendix A): Delta u, Delta v (sum of the background translation,
working px), Delta z = z(t_e) - z(t_s) of the depth signal used (metres for the fused
depth, relative units for the image cue z~).

Normalisation (``normalize``), hierarchical as in the paper: (1) within-video z-score
of every dimension over that video's events where it applies; (2) dataset-level
robust scaling: (x - p50) / (p95 - p5) over all videos' events where it applies,
clipped to +-clip; (3) each row scaled to unit l2 norm over its unmasked dimensions.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .camera_motion import aggregate_motion
from .params import RepresentationParams

__all__ = ["EVENT_TYPES", "FEATURE_GROUPS", "FEATURE_NAMES", "STATE_DIM", "TYPE_GROUPS",
           "Event", "type_mask", "event_features", "normalize"]

EVENT_TYPES = ("interaction", "depth", "visibility", "contamination")

FEATURE_GROUPS: dict[str, tuple[str, ...]] = {
    "kin": ("speed_mean", "speed_peak", "speed_var", "acc_mean", "acc_peak", "tip_visible_frac"),
    "bio": ("sdef_mean", "sdef_peak", "sdef_var", "sdef_energy"),
    "nav": ("depth_dir", "depth_abs_dlogz", "depth_rate_mean"),
    "vis": ("f_q10", "f_q50", "f_q90", "c_q10", "c_q50", "c_q90", "v_min",
            "scont_q50", "scont_q90", "scont_max"),
    "time": ("duration",),
    "act": ("delta_u", "delta_v", "delta_z"),
}
_STATE_GROUPS = ("kin", "bio", "nav", "vis", "time")
FEATURE_NAMES: tuple[str, ...] = tuple(n for g in _STATE_GROUPS for n in FEATURE_GROUPS[g]) + \
    FEATURE_GROUPS["act"]
STATE_DIM = sum(len(FEATURE_GROUPS[g]) for g in _STATE_GROUPS)
TYPE_GROUPS: dict[str, tuple[str, ...]] = {
    "interaction": ("kin", "bio", "time", "act"),
    "depth": ("kin", "nav", "time", "act"),
    "visibility": ("vis", "time", "act"),
    "contamination": ("vis", "time", "act"),
}


@dataclass
class Event:
    type: str
    subtype: str
    t_s: float
    t_e: float
    x: np.ndarray = field(default_factory=lambda: np.zeros(len(FEATURE_NAMES)))
    mask: np.ndarray = field(default_factory=lambda: np.zeros(len(FEATURE_NAMES), bool))
    instrument: str = ""            # interaction: the instrument's identity ("left" / "right"; "" unknown)
    pan: tuple[float, float] | None = None   # the camera's own pan over the event (rad, +x right, +y down;
                                             # kinematic_depth.camera_motion), None without joint states
    axial: float | None = None               # its travel along its optical axis (m, + advance), likewise

    @property
    def duration(self) -> float:
        return self.t_e - self.t_s

    @property
    def state(self) -> np.ndarray:
        return self.x[:STATE_DIM]

    @property
    def action(self) -> np.ndarray:
        return self.x[STATE_DIM:]

    def attrs(self) -> dict[str, float]:
        return {n: float(v) for n, v, m in zip(FEATURE_NAMES, self.x, self.mask) if m}

    def to_json(self) -> dict[str, Any]:
        d = {"type": self.type, "subtype": self.subtype, "t_s": round(self.t_s, 4),
             "t_e": round(self.t_e, 4), "x": [float(v) for v in self.x],
             "mask": [int(m) for m in self.mask], "attrs": self.attrs()}
        if self.instrument:
            d["instrument"] = self.instrument
        if self.pan is not None:
            d["pan_rad"] = [round(float(a), 6) for a in self.pan]
        if self.axial is not None:
            d["axial_m"] = round(float(self.axial), 6)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Event":
        x = np.asarray(d.get("x", np.zeros(len(FEATURE_NAMES))), float)
        m = np.asarray(d.get("mask", np.zeros(len(FEATURE_NAMES))), bool)
        pan, axial = d.get("pan_rad"), d.get("axial_m")
        return cls(d["type"], d.get("subtype", ""), float(d["t_s"]), float(d["t_e"]), x, m,
                   str(d.get("instrument", "")), None if pan is None else (float(pan[0]), float(pan[1])),
                   None if axial is None else float(axial))


def type_mask(etype: str) -> np.ndarray:
    if etype not in TYPE_GROUPS:
        raise ValueError(f"unknown event type {etype!r}")
    names = {n for g in TYPE_GROUPS[etype] for n in FEATURE_GROUPS[g]}
    return np.array([n in names for n in FEATURE_NAMES])


def _q(x: np.ndarray, q: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else 0.0


def event_features(sig: Any, etype: str, t_s: float, t_e: float,
                   f_rel: np.ndarray, c_rel: np.ndarray, v: np.ndarray,
                   logz: np.ndarray | None = None, instrument: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """x_k (masked) and its mask for one interval; ``sig`` is a signals.Signals.

    f_rel, c_rel, v: F / F_ref, C / C_ref and V per frame (visibility.py references);
    logz: the depth signal used (default the image cue sig.logz); instrument: the column of
    the identified instrument whose tip the kinematic and deformation descriptors follow
    (None: the tracked tool).
    """
    logz = sig.logz if logz is None else logz
    t = sig.t
    sel = (t >= t_s - 1e-9) & (t <= t_e + 1e-9)
    if not sel.any():
        sel = np.zeros(t.size, bool)
        sel[int(np.argmin(np.abs(t - t_s)))] = True
    if instrument is None:
        sp, ac, sd, seen = sig.tip_speed[sel], sig.tip_acc[sel], sig.sdef[sel], sig.tip_visible[sel]
    else:
        k = instrument
        sp, ac = sig.inst_speed[sel, k], sig.inst_acc[sel, k]
        sd, seen = sig.inst_sdef[sel, k], sig.inst_visible[sel, k]
    dt = np.gradient(t)[sel] if t.size > 1 else np.ones(1)
    du, dv, dz = aggregate_motion(t, sig.du, sig.dv, np.exp(logz), t_s, t_e)
    lzs, lze = float(np.interp(t_s, t, logz)), float(np.interp(t_e, t, logz))
    dur = max(t_e - t_s, 1e-9)
    vals = {
        "speed_mean": float(sp.mean()), "speed_peak": float(sp.max()), "speed_var": float(sp.var()),
        "acc_mean": float(ac.mean()), "acc_peak": float(ac.max()),
        "tip_visible_frac": float(seen.mean()),
        "sdef_mean": float(sd.mean()), "sdef_peak": float(sd.max()), "sdef_var": float(sd.var()),
        "sdef_energy": float(np.sum(sd * dt)),
        "depth_dir": float(np.sign(lze - lzs)), "depth_abs_dlogz": abs(lze - lzs),
        "depth_rate_mean": (lze - lzs) / dur,
        "f_q10": _q(f_rel[sel], 10), "f_q50": _q(f_rel[sel], 50), "f_q90": _q(f_rel[sel], 90),
        "c_q10": _q(c_rel[sel], 10), "c_q50": _q(c_rel[sel], 50), "c_q90": _q(c_rel[sel], 90),
        "v_min": float(np.nanmin(v[sel])) if np.isfinite(v[sel]).any() else 0.0,
        "scont_q50": _q(sig.s_cont[sel], 50), "scont_q90": _q(sig.s_cont[sel], 90),
        "scont_max": float(np.nanmax(sig.s_cont[sel])) if np.isfinite(sig.s_cont[sel]).any() else 0.0,
        "duration": t_e - t_s,
        "delta_u": du, "delta_v": dv, "delta_z": dz,
    }
    m = type_mask(etype)
    x = np.array([vals[n] for n in FEATURE_NAMES], float)
    x = np.where(m & np.isfinite(x), x, 0.0)
    return x, m


def normalize(videos: Sequence[Sequence[Event]] | Sequence[tuple[np.ndarray, np.ndarray]],
              params: RepresentationParams | None = None) -> list[np.ndarray]:
    """Hierarchical normalisation of the events of several videos.

    ``videos``: per video either a list of Events or an (X, M) pair (n x d values and
    masks).  Returns the normalised X per video (masked dimensions 0, rows of unit
    l2 norm over the unmasked ones; an all-zero row stays zero).
    """
    p = params or RepresentationParams()
    Xs: list[np.ndarray] = []
    Ms: list[np.ndarray] = []
    for v in videos:
        if isinstance(v, tuple):
            X, M = np.asarray(v[0], float), np.asarray(v[1], bool)
        else:
            evs = list(v)
            d = len(FEATURE_NAMES)
            X = np.array([e.x for e in evs], float).reshape(len(evs), d)
            M = np.array([e.mask for e in evs], bool).reshape(len(evs), d)
        if X.shape != M.shape:
            raise ValueError(f"values {X.shape} and masks {M.shape} differ in shape")
        Xs.append(X)
        Ms.append(M)
    if not Xs:
        return []
    d = Xs[0].shape[1]
    # (1) within-video z-score
    Zs = []
    for X, M in zip(Xs, Ms):
        Z = np.zeros_like(X)
        for j in range(d):
            mj = M[:, j]
            if mj.any():
                col = X[mj, j]
                Z[mj, j] = (col - col.mean()) / max(float(col.std()), p.zscore_eps)
        Zs.append(Z)
    # (2) dataset robust 5-95 % scaling
    allZ = np.vstack(Zs) if Zs else np.zeros((0, d))
    allM = np.vstack(Ms) if Ms else np.zeros((0, d), bool)
    med = np.zeros(d)
    span = np.ones(d)
    for j in range(d):
        col = allZ[allM[:, j], j]
        if col.size:
            lo, mid, hi = np.percentile(col, [p.robust_lo, 50.0, p.robust_hi])
            med[j] = mid
            span[j] = hi - lo if hi - lo > p.zscore_eps else 1.0
    out = []
    for Z, M in zip(Zs, Ms):
        R = np.clip((Z - med) / span, -p.clip, p.clip)
        R = np.where(M, R, 0.0)
        # (3) row l2
        nrm = np.linalg.norm(R, axis=1, keepdims=True)
        out.append(np.where(nrm > 0, R / np.where(nrm > 0, nrm, 1.0), 0.0))
    return out
