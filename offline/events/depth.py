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

__all__ = ["detect_depth", "depth_signal", "camera_track_of", "axial_travel_of", "METRIC_DEPTH_SOURCES"]

# depth_signal's sources whose z is in metres (from the joint states); "image" is relative
METRIC_DEPTH_SOURCES = ("parallax", "fused")


def depth_signal(sig, p: DepthParams | None = None, urdf_path: str = "", cutoff_hz: float = 2.5,
                 order: int = 2) -> tuple[np.ndarray, str, float]:
    """(log z, source, Z0) for a signals.Signals.

    ``p.source == "fused"`` and the bag had joint states: z(t) in metres from the camera's
    axial travel plus the motion-parallax measurements of the tissue at the image centre
    (kinematic_depth.surface_offset_smoother; source "parallax"); with too few parallax
    measurements z = Z0 - s(t), Z0 from the image scale (source "fused"); else, or with
    ``p.source == "image"``, the image cue log z~.  Low-passed; cached on ``sig``.
    """
    from .signals import lowpass

    p = p or DepthParams()
    if p.source not in ("fused", "image"):
        raise ValueError(f"depth source must be 'fused' or 'image', not {p.source!r}")
    if p.source == "image" or sig.joint_q.size == 0 or sig.joint_t.size < 2:
        return sig.logz, "image", float("nan")
    key = (p.par_slope, p.par_min_measurements, p.par_flow_noise_px, p.par_rel_floor, p.par_dz_rel_sd,
           p.par_dz_slope, cutoff_hz, order)
    cache = getattr(sig, "_fused_cache", None)
    if cache is not None and cache[0] == key:
        return cache[1]
    from .kinematic_depth import axial_travel, fused_log_depth, parallax_rel_sd, surface_offset_smoother

    track = camera_track_of(sig, urdf_path)
    if track is None:                                # joints that do not fit the URDF
        out = (sig.logz, "image", float("nan"))
        sig._fused_cache = (key, out)
        return out
    P, Ax = track
    rho = sig.par_rho if sig.par_rho.size == sig.n else np.full(sig.n, np.nan)
    px = sig.par_px if sig.par_px.size == sig.n else np.zeros(sig.n)
    rel = parallax_rel_sd(px, p.par_flow_noise_px, p.par_rel_floor)
    n_meas = int((np.isfinite(rho) & (rho > 0) & np.isfinite(rel)).sum())
    if n_meas >= p.par_min_measurements:
        dz = sig.par_dz if sig.par_dz.size == sig.n else None
        z, _ = surface_offset_smoother(P, Ax, rho, rel, slope=p.par_slope, dz_next=dz,
                                       dz_rel_sd=p.par_dz_rel_sd, dz_slope=p.par_dz_slope)
        z = np.clip(z, 0.2 * float(np.nanmedian(z)), None)     # never through the tissue
        out = (lowpass(np.log(z), sig.fps, cutoff_hz, order), "parallax", float(z[0]))
    else:
        lz, z0 = fused_log_depth(sig.t, axial_travel(P, Ax), sig.logz, sig.motion_ok)
        out = ((lowpass(lz, sig.fps, cutoff_hz, order), "fused", z0) if np.isfinite(z0)
               else (sig.logz, "image", float("nan")))
    sig._fused_cache = (key, out)
    return out


def camera_track_of(sig, urdf_path: str = "") -> tuple[np.ndarray, np.ndarray] | None:
    """The camera's position and optical axis per frame from the joint states
    (`kinematic_depth.camera_track`), or None (no joint states, or joints that do not fit the
    URDF). Cached on ``sig``: the depth signal and the axial travel both need it."""
    cache = getattr(sig, "_track_cache", None)
    if cache is not None and cache[0] == urdf_path:
        return cache[1]
    track = None
    if sig.joint_q.size and sig.joint_t.size >= 2:
        from .kinematic_depth import camera_track
        try:
            track = camera_track(sig.t, sig.joint_t, sig.joint_q, urdf_path or None, sig.joint_names or None)
        except (ValueError, OSError, RuntimeError):
            track = None
    sig._track_cache = (urdf_path, track)
    return track


def axial_travel_of(sig, urdf_path: str = "") -> np.ndarray | None:
    """s(t): the camera's travel along its own axis (m) per frame from the joint states, or None
    (no joint states, or joints that do not fit the URDF)."""
    from .kinematic_depth import axial_travel

    track = camera_track_of(sig, urdf_path)
    return None if track is None else axial_travel(*track)


def detect_depth(t: np.ndarray, logz: np.ndarray, p: DepthParams | None = None,
                 axial: np.ndarray | None = None) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, "advance" | "retreat")], in time order. ``axial``: the camera's axial travel
    s(t) (m, `axial_travel_of`); with it, a change the scope's own travel explains less than
    ``relief_axial_frac`` of (the view panned over a fold, or parallax noise while panning)
    must last ``relief_t_min_s``."""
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
            if not (abs(dz) > delta_min and np.sign(dz) == sign):
                continue
            if axial is not None and p.relief_t_min_s > 0 and b - a < p.relief_t_min_s - 1e-9:
                ds = float(np.interp(b, t, axial) - np.interp(a, t, axial))
                if abs(ds) < p.relief_axial_frac * abs(dz):
                    continue
            out.append((a, b, name))
    out.sort()
    return out
