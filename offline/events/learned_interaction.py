"""Learned interaction detector: a small temporal convolution net over the parser's signals.

Why: the threshold rules of `interaction.py` miss a third of the interactions on procedures
they were never tuned on (a still press has no tip speed, so no "intent"; two tools'
overlapping actions merge into one interval; back-to-back actions of one tool merge). The
per-frame signals do carry them: S_def at each instrument's tip, the view's non-rigidity,
tip speeds, visibility. A net reads them over a few seconds of context and says, per frame,
whether the primary tool (the one the camera follows) and the secondary tool (counter-traction)
are acting on tissue, and where an action starts or ends; intervals are decoded from that.

- Input: `signal_features` (frames x channels; no pixels, no truth), resampled to
  ``rate_hz`` so that the receptive field (65 samples, about 4.3 s) does not depend on the recording's fps.
- Output channels: primary active, secondary active, primary start / end, secondary start /
  end (Gaussian bumps of ``boundary_sigma_s`` around the annotated boundaries).
- Decoding: per role, runs of active > ``threshold``, split where the start and the end
  bumps peak together above ``boundary_peak`` (one action ends as the next begins), pieces
  shorter than ``t_min_s`` dropped. The two roles give two events where two tools act at once.
- Training (`fit`): the simulator's annotated intervals of training procedures are the
  labels, as a lab's annotated recordings would be; the parser itself never reads a truth
  file. An ensemble of ``n_models`` nets (seeds ``random_state + i``) is averaged.

Estimator API as in scikit-learn: parameters stored untouched in ``__init__``, ``fit`` returns
self, the fitted state ends in ``_``; ``save`` / ``load`` keep the weights, the feature
normalisation and the parameters in one torch file (``offline/events/models/``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .intervals import runs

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
N_OUT = 2 + 2 * len(ROLES)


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
    """[(t_s, t_e, role)] from per-frame probabilities (N_OUT x frames, at the times t)."""
    t = np.asarray(t, float)
    out = []
    for r, role in enumerate(ROLES):
        b = np.minimum(prob[2 + 2 * r], prob[3 + 2 * r])      # an end and a start at once
        for i0, i1 in runs(prob[r] > threshold):
            cuts = [i0]
            for j in range(i0 + 1, i1 - 1):
                if b[j] > boundary_peak and b[j] >= b[j - 1] and b[j] >= b[j + 1] and j - cuts[-1] >= min_split_frames:
                    cuts.append(j)
            cuts.append(i1)
            for a, c in zip(cuts[:-1], cuts[1:]):
                if t[c - 1] - t[a] >= t_min_s - 1e-9:
                    out.append((float(t[a]), float(t[c - 1]), role))
    out.sort()
    return out


def _net(n_in: int, hidden: int, dilations: Sequence[int], kernel: int, dropout: float):
    import torch.nn as nn

    layers: list[Any] = []
    c = n_in
    for d in dilations:
        layers += [nn.Conv1d(c, hidden, kernel, padding=d * (kernel // 2), dilation=d), nn.GELU(), nn.Dropout(dropout)]
        c = hidden
    layers.append(nn.Conv1d(c, N_OUT, 1))
    return nn.Sequential(*layers)


class InteractionDetector:
    """Per-frame interaction probabilities for the primary and the secondary tool, and their intervals."""

    def __init__(self, hidden: int = 32, dilations: Sequence[int] = (1, 2, 4, 8, 1), kernel: int = 5,
                 dropout: float = 0.1, rate_hz: float = 15.0, window_s: float = 20.0, batch_size: int = 16,
                 steps: int = 1500, lr: float = 3e-3, weight_decay: float = 1e-3, boundary_weight: float = 3.0,
                 boundary_sigma_s: float = 0.1, gain_jitter: float = 0.2, noise: float = 0.05,
                 n_models: int = 3, threshold: float = 0.5, boundary_peak: float = 0.3, t_min_s: float = 0.6,
                 random_state: int = 0) -> None:
        self.hidden = hidden
        self.dilations = dilations
        self.kernel = kernel
        self.dropout = dropout
        self.rate_hz = rate_hz
        self.window_s = window_s
        self.batch_size = batch_size
        self.steps = steps
        self.lr = lr
        self.weight_decay = weight_decay
        self.boundary_weight = boundary_weight
        self.boundary_sigma_s = boundary_sigma_s
        self.gain_jitter = gain_jitter
        self.noise = noise
        self.n_models = n_models
        self.threshold = threshold
        self.boundary_peak = boundary_peak
        self.t_min_s = t_min_s
        self.random_state = random_state

    def get_params(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(self).items() if not k.endswith("_")}

    # ------------------------------------------------------------------ data
    def _grid(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        n = max(2, int(np.floor((t[-1] - t[0]) * self.rate_hz)) + 1)
        return t[0] + np.arange(n) / self.rate_hz

    def _resample(self, t: np.ndarray, X: np.ndarray, tg: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(tg, t, x) for x in X], 0).astype(np.float32)

    def _targets(self, tg: np.ndarray, intervals: Sequence[tuple[float, float, str]]) -> np.ndarray:
        Y = np.zeros((N_OUT, tg.size), np.float32)
        for a, b, role in intervals:
            r = ROLES.index(role)
            Y[r] = np.maximum(Y[r], (tg >= a) & (tg <= b))
            for ch, c in ((2 + 2 * r, a), (3 + 2 * r, b)):
                Y[ch] = np.maximum(Y[ch], np.exp(-0.5 * ((tg - c) / self.boundary_sigma_s) ** 2))
        return Y

    # ------------------------------------------------------------------ fit / predict
    def fit(self, signals: Sequence[Any], intervals: Sequence[Sequence[tuple[float, float, str]]]) -> "InteractionDetector":
        """signals: one `Signals` per procedure; intervals: its annotated (t_s, t_e, role), in the
        signals' time base, role in ROLES."""
        import torch

        if len(signals) != len(intervals) or not signals:
            raise ValueError("fit needs one list of intervals per Signals, and at least one")
        seqs = []
        for sig, iv in zip(signals, intervals):
            tg = self._grid(sig.t)
            seqs.append((self._resample(sig.t, signal_features(sig), tg), self._targets(tg, iv)))
        # training windows of window_s, or of the shortest procedure when one is shorter
        L = min(int(round(self.window_s * self.rate_hz)), min(x.shape[1] for x, _ in seqs) - 1)
        if L < 2 * self.rate_hz:
            raise ValueError("a procedure is shorter than 2 s: too short to train on")
        A = np.concatenate([x for x, _ in seqs], 1)
        self.mean_, self.scale_ = A.mean(1), A.std(1) + 1e-3
        w = torch.tensor([1.0] * len(ROLES) + [self.boundary_weight] * (N_OUT - len(ROLES)))[None, :, None]
        bce = torch.nn.BCEWithLogitsLoss(reduction="none")
        self.nets_ = []
        self.loss_ = []
        for m in range(self.n_models):
            seed = self.random_state + m
            torch.manual_seed(seed)
            rng = np.random.default_rng(seed)
            net = _net(A.shape[0], self.hidden, self.dilations, self.kernel, self.dropout)
            opt = torch.optim.AdamW(net.parameters(), lr=self.lr, weight_decay=self.weight_decay)
            net.train()
            for _ in range(self.steps):
                xs, ys = [], []
                for _ in range(self.batch_size):
                    X, Y = seqs[rng.integers(len(seqs))]
                    i = rng.integers(0, X.shape[1] - L + 1)
                    x = (X[:, i:i + L] - self.mean_[:, None]) / self.scale_[:, None]
                    x = x * rng.uniform(1 - self.gain_jitter, 1 + self.gain_jitter, (x.shape[0], 1)) \
                        + rng.normal(0.0, self.noise, x.shape)
                    xs.append(x.astype(np.float32))
                    ys.append(Y[:, i:i + L])
                loss = (bce(net(torch.from_numpy(np.stack(xs))), torch.from_numpy(np.stack(ys))) * w).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
            net.eval()
            self.nets_.append(net)
            self.loss_.append(float(loss.detach()))
        return self

    def predict_proba(self, sig) -> np.ndarray:
        """(N_OUT, frames) probabilities at the signals' frame times (the ensemble's mean)."""
        import torch

        t = np.asarray(sig.t, float)
        if t.size < 2:
            return np.zeros((N_OUT, t.size), np.float32)
        tg = self._grid(t)
        x = (self._resample(t, signal_features(sig), tg) - self.mean_[:, None]) / self.scale_[:, None]
        with torch.no_grad():
            xt = torch.from_numpy(x.astype(np.float32))[None]
            p = np.mean([torch.sigmoid(net(xt))[0].numpy() for net in self.nets_], 0)
        return np.stack([np.interp(t, tg, c) for c in p], 0)

    def predict(self, sig) -> list[tuple[float, float, str]]:
        """[(t_s, t_e, role)]: the decoded interactions of one recording."""
        if np.asarray(sig.t).size < 2:
            return []
        return decode_intervals(sig.t, self.predict_proba(sig), self.threshold, self.boundary_peak, self.t_min_s)

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path, provenance: dict[str, Any] | None = None) -> None:
        import torch

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        torch.save({"format": "lapcam-interaction-detector/1", "params": self.get_params(),
                    "features": list(FEATURE_NAMES), "mean": self.mean_.tolist(), "scale": self.scale_.tolist(),
                    "state_dicts": [n.state_dict() for n in self.nets_], "loss": self.loss_,
                    "provenance": provenance or {}}, path)

    @classmethod
    def load(cls, path: str | Path) -> "InteractionDetector":
        import torch

        doc = torch.load(path, map_location="cpu", weights_only=True)
        if doc.get("format") != "lapcam-interaction-detector/1":
            raise ValueError(f"{path}: not a lapcam interaction detector (format {doc.get('format')!r})")
        if list(doc["features"]) != list(FEATURE_NAMES):
            raise ValueError(f"{path}: trained on other features than this code computes")
        p = dict(doc["params"])
        p["dilations"] = tuple(p["dilations"])
        det = cls(**p)
        det.mean_, det.scale_ = np.asarray(doc["mean"], np.float32), np.asarray(doc["scale"], np.float32)
        det.nets_ = []
        for sd in doc["state_dicts"]:
            net = _net(len(FEATURE_NAMES), det.hidden, det.dilations, det.kernel, det.dropout)
            net.load_state_dict(sd)
            net.eval()
            det.nets_.append(net)
        det.loss_ = list(doc.get("loss", []))
        det.provenance_ = dict(doc.get("provenance", {}))
        return det


_CACHE: dict[str, InteractionDetector] = {}


def load_detector(path: str | Path = "") -> InteractionDetector:
    """The detector at path ("" = the bundled one), loaded once per process."""
    key = str(Path(path).resolve()) if path else str(BUNDLED_MODEL)
    if key not in _CACHE:
        _CACHE[key] = InteractionDetector.load(key)
    return _CACHE[key]
