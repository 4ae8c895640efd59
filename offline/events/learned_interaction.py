"""Learned interaction detector: a small temporal convolution net over the parser's signals.

Why: the threshold rules of `interaction.py` miss a third of the interactions on procedures
they were never tuned on (a still press has no tip speed, so no "intent"; two tools'
overlapping actions merge into one interval; back-to-back actions of one tool merge). The
per-frame signals do carry them: S_def at each instrument's tip, the view's non-rigidity,
tip speeds, visibility. A net (`temporal_net.SignalTCN`) reads them over a few seconds of
context and says, per frame, whether the primary tool (the one the camera follows) and the
secondary tool (counter-traction) are acting on tissue, and where an action starts or ends;
intervals are decoded from that. The two roles give two events where two tools act at once.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .temporal_net import SignalTCN
from .temporal_net import decode_intervals as _decode

__all__ = ["FEATURE_NAMES", "ROLES", "BUNDLED_MODEL", "InteractionDetector", "signal_features",
           "decode_intervals", "load_detector"]

ROLES = ("primary", "secondary")
BUNDLED_MODEL = Path(__file__).resolve().parent / "models" / "interaction_tcn.pt"
FEATURE_NAMES = (
    "log_sdef", "log_sdef_raw", "log_sdef_near", "log_sdef_ref", "nonrigid", "log_tip_speed", "log_tip_acc",
    "tip_visible", "n_tips", "du", "dv", "dlogs_x10", "motion_ok",
    "log_inst0_sdef", "log_inst0_sdef_raw", "log_inst0_speed", "inst0_visible",
    "log_inst1_sdef", "log_inst1_sdef_raw", "log_inst1_speed", "inst1_visible",
)
N_OUT = 3 * len(ROLES)


def signal_features(sig) -> np.ndarray:
    """(channels, frames) float32 from a `Signals`: magnitudes as log1p, NaN as 0, clipped.
    Signals without the identified instruments (older files) give zeros in their channels."""
    n = sig.n

    def lg(a) -> np.ndarray:
        return np.log1p(np.abs(np.nan_to_num(np.asarray(a, float))))

    def col(a, k) -> np.ndarray:
        a = np.asarray(a)
        return a[:, k].astype(float) if a.ndim == 2 and a.shape[0] == n else np.zeros(n)

    nonrigid = 1.0 - np.where(sig.motion_ok, sig.inlier_frac, 0.0)
    f = [lg(sig.sdef), lg(sig.sdef_raw), lg(sig.sdef_near), lg(sig.sdef_ref), nonrigid, lg(sig.tip_speed),
         lg(sig.tip_acc), sig.tip_visible.astype(float),
         sig.n_tips.astype(float) if sig.n_tips.size == n else sig.tip_visible.astype(float),
         np.nan_to_num(sig.du), np.nan_to_num(sig.dv), 10.0 * np.nan_to_num(sig.dlogs), sig.motion_ok.astype(float)]
    for k in range(2):
        f += [lg(col(sig.inst_sdef, k)), lg(col(sig.inst_sdef_raw, k)), lg(col(sig.inst_speed, k)),
              col(sig.inst_visible, k)]
    return np.clip(np.nan_to_num(np.stack(f, 0)), -10.0, 10.0).astype(np.float32)


def decode_intervals(t: np.ndarray, prob: np.ndarray, threshold: float = 0.5, boundary_peak: float = 0.3,
                     t_min_s: float = 0.6, min_split_frames: int = 4) -> list[tuple[float, float, str]]:
    """[(t_s, t_e, role)] from the interaction net's per-frame probabilities (N_OUT x frames)."""
    return _decode(t, prob, threshold, boundary_peak, t_min_s, min_split_frames, ROLES)


class InteractionDetector(SignalTCN):
    """Per-frame interaction probabilities for the primary and the secondary tool, and their intervals."""

    ROLES = ROLES
    FEATURE_NAMES = FEATURE_NAMES
    FORMAT = "lapcam-interaction-detector/1"
    KIND = "interaction"

    def features(self, sig, params=None) -> np.ndarray:
        return signal_features(sig)


_CACHE: dict[str, InteractionDetector] = {}


def load_detector(path: str | Path = "") -> InteractionDetector:
    """The detector at path ("" = the bundled one), loaded once per process."""
    key = str(Path(path).resolve()) if path else str(BUNDLED_MODEL)
    if key not in _CACHE:
        _CACHE[key] = InteractionDetector.load(key)
    return _CACHE[key]
