"""Learned depth-change detector: the temporal net of `temporal_net.py` over the depth signals.

Why: the rules of `depth.py` threshold the rate of one estimated depth signal. On held-out
procedures they miss short relief changes (the view pans over a fold, 5-10 mm in about a
second) where the parallax depth moves less than the truth, and they fire on short dips of
the parallax depth while panning (`docs/events.md`). Whether a change is the scope's own
travel or relief, and whether a dip is noise, shows in several signals over seconds at once:
the depth's level and rate, the scope's axial travel from the joint states, the flow's scale
cue, the pan speed, how much parallax the fit had. The net reads them, and the rules' own
events as two more channels, so that it starts from what the rules find.

Roles: "advance" (the working distance falls) and "retreat" (it grows), the subtypes the
rules give. Features are computed with the parser's own `EventParams` (its depth source and
filter), so a model sees at inference what it saw in training.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .depth import METRIC_DEPTH_SOURCES, axial_travel_of, depth_signal, detect_depth
from .temporal_net import SignalTCN

__all__ = ["DEPTH_FEATURES", "DEPTH_ROLES", "BUNDLED_DEPTH_MODEL", "DepthDetector", "depth_features",
           "load_depth_detector"]

DEPTH_ROLES = ("advance", "retreat")
BUNDLED_DEPTH_MODEL = Path(__file__).resolve().parent / "models" / "depth_tcn.pt"
DEPTH_FEATURES = (
    "log_z_rel", "dlogz_dt", "axial_rate_rel", "metric", "image_dlogz_dt", "du", "dv", "dlogs_x10", "motion_ok",
    "log_parallax_px", "parallax_ok", "brightness_rel", "rules_advance", "rules_retreat",
)


def depth_features(sig, params=None) -> np.ndarray:
    """(channels, frames) float32: the depth signal as the parser computes it (its level against
    the recording's median, its rate), the scope's axial speed relative to the median working
    distance (0 without joint states), the image cue's rate, background motion, parallax
    quality, brightness, and the rule detector's events. NaN as 0, clipped."""
    from .params import EventParams

    p = params or EventParams()
    t = np.asarray(sig.t, float)
    n = t.size
    logz, src, _ = depth_signal(sig, p.depth, p.signals.urdf_path, p.signals.depth_cutoff_hz,
                                p.signals.depth_filter_order)
    logz = np.nan_to_num(np.asarray(logz, float))
    metric = src in METRIC_DEPTH_SOURCES
    axial = axial_travel_of(sig, p.signals.urdf_path) if metric else None
    med = float(np.median(logz)) if n else 0.0

    def rate(x) -> np.ndarray:
        return np.gradient(np.asarray(x, float), t) if n >= 2 else np.zeros(n)

    ax_rate = rate(axial) / np.exp(med) if axial is not None else np.zeros(n)
    rules = np.zeros((2, n))
    if n >= 3:
        for a, b, sub in detect_depth(t, logz, p.depth, axial):
            rules[DEPTH_ROLES.index(sub), (t >= a - 1e-9) & (t <= b + 1e-9)] = 1.0
    par_px = sig.par_px if sig.par_px.size == n else np.zeros(n)
    rho = sig.par_rho if sig.par_rho.size == n else np.full(n, np.nan)
    bright = sig.brightness if sig.brightness.size == n else np.ones(n)
    b_med = float(np.nanmedian(bright)) if n and np.isfinite(bright).any() else 1.0
    f = [logz - med, rate(logz), ax_rate, np.full(n, float(metric)), np.nan_to_num(sig.dlogz_dt),
         np.nan_to_num(sig.du), np.nan_to_num(sig.dv), 10.0 * np.nan_to_num(sig.dlogs), sig.motion_ok.astype(float),
         np.log1p(np.abs(np.nan_to_num(par_px))), (np.isfinite(rho) & (rho > 0)).astype(float),
         np.asarray(bright, float) / max(b_med, 1e-6), rules[0], rules[1]]
    return np.clip(np.nan_to_num(np.stack(f, 0)), -10.0, 10.0).astype(np.float32)


class DepthDetector(SignalTCN):
    """Per-frame probabilities of an advance and a retreat along the optical axis, and their intervals."""

    ROLES = DEPTH_ROLES
    FEATURE_NAMES = DEPTH_FEATURES
    FORMAT = "lapcam-depth-detector/1"
    KIND = "depth"

    def features(self, sig, params=None) -> np.ndarray:
        return depth_features(sig, params)


_CACHE: dict[str, DepthDetector] = {}


def load_depth_detector(path: str | Path = "") -> DepthDetector:
    """The depth detector at path ("" = the bundled one), loaded once per process."""
    key = str(Path(path).resolve()) if path else str(BUNDLED_DEPTH_MODEL)
    if key not in _CACHE:
        _CACHE[key] = DepthDetector.load(key)
    return _CACHE[key]
