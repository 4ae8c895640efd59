"""The paper's closed-loop metrics (Section IV-C) as pure functions on arrays.

Time stamps are in seconds, pixels in px, positions in m. No rclpy, no I/O.

Conventions (read once, they hold for every function):
- Missing data is NaN. A sample with a NaN in it is left out of an average; a
  metric that has nothing left to average returns NaN with a reason, never raises.
  Scalar metrics return a ``MetricValue``: a ``float`` that also carries ``.n`` (the
  samples used) and ``.reason`` (why it is NaN; empty when it is a number).
  Multi-valued metrics return small result objects that can be read both as
  attributes and as a mapping (``res.mean`` or ``res["mean"]``).
- Malformed input (wrong shapes, mismatched lengths, time going backwards) is a
  programming error and raises ValueError with a message (repeated time stamps
  are accepted; resampling keeps the first sample of each).
- Frequency-domain metrics need uniform sampling: time stamps that are not uniform
  (relative spread of the intervals > 1 %) are resampled by linear interpolation onto
  a uniform grid at the median interval; interior NaN gaps are linearly
  interpolated, leading/trailing NaNs dropped (the result says how many samples
  were filled in).

Where the printed formulas need a choice (docs: ../shared/DESIGN.md "Notes on the
paper's metric definitions"):
- High-frequency ratio R: reported exactly as printed (the denominator sums
  |M(k)|^2 over all k = 0..N-1, the k = 0 term being the trajectory's mean position,
  which by itself makes R tiny for a scope far from the origin) and with the mean
  removed (what says something about smoothness). Both halves of the two-sided DFT
  are used, frequency |f_k| (f_k = k fs / N for k <= N/2, (k - N) fs / N above), so
  the denominator is literally the printed sum; for a real signal the spectrum is
  symmetric and this equals the one-sided ratio computed consistently.
- Pose jitter J: the RMS of the high-frequency velocity, J = sqrt(mean ||v_jit||^2)
  (the text's definition; the printed formula omits the square, its value is given
  as ``J_printed``). v_low is a zero-phase Butterworth low-pass (order 4,
  scipy.signal.filtfilt, default cut-off 2 Hz); velocity from positions by central
  finite differences (numpy.gradient).
- e_depth is on the penetration ratio lambda (dimensionless); mm along the shaft
  when the scope length is given.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Iterator

import numpy as np

__all__ = [
    "MetricValue", "centering_error", "image_shaking", "ShakingResult", "time_to_target",
    "depth_error", "DepthError", "high_frequency_ratio", "HighFrequencyRatio", "pose_jitter",
    "PoseJitter", "rcm_error_stats", "RcmErrorStats", "fraction_in_view",
]


# =============================================================================== results
class MetricValue(float):
    """A float with the number of samples used and, when NaN, the reason."""

    n: int
    reason: str

    def __new__(cls, value: float, n: int = 0, reason: str = "") -> "MetricValue":
        obj = super().__new__(cls, value)
        obj.n = int(n)
        obj.reason = reason
        return obj

    def __repr__(self) -> str:
        if self.reason:
            return f"MetricValue(nan, n={self.n}, reason={self.reason!r})"
        return f"MetricValue({float(self)!r}, n={self.n})"

    def __reduce__(self):
        return (MetricValue, (float(self), self.n, self.reason))


def _nan(reason: str, n: int = 0) -> MetricValue:
    return MetricValue(math.nan, n, reason)


class _Result(Mapping):
    """Dataclass results readable as a mapping too (``r["mean"]``, ``dict(r)``)."""

    def __getitem__(self, key: str) -> Any:
        if key in self._keys():
            return getattr(self, key)
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys())

    def __len__(self) -> int:
        return len(self._keys())

    def _keys(self) -> list[str]:
        return [f.name for f in fields(self)]  # type: ignore[arg-type]


# =============================================================================== helpers
def _as_1d(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def _as_2d(x: Any, name: str, cols: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1 and cols is not None and a.shape[0] == cols:
        a = a.reshape(1, cols)
    if a.ndim != 2 or (cols is not None and a.shape[1] != cols):
        want = f"(N, {cols})" if cols else "(N, D)"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a


def _check_time(t: np.ndarray, n: int) -> None:
    if t.shape[0] != n:
        raise ValueError(f"time stamps ({t.shape[0]}) and samples ({n}) differ in length")
    ft = t[np.isfinite(t)]
    if ft.size != t.size:
        raise ValueError("time stamps must be finite")
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise ValueError("time stamps must not decrease")


def _uniform(t: np.ndarray, x: np.ndarray) -> tuple[float, np.ndarray, int, str]:
    """Uniformly sampled version of x(t) (N, D): (fs, x_u, n_filled, reason).

    Leading/trailing rows with NaN are dropped, interior NaNs linearly interpolated,
    non-uniform time stamps resampled at the median interval.
    """
    keep = np.r_[True, np.diff(t) > 0]          # repeated time stamps: keep the first
    t, x = t[keep], x[keep]
    good = np.all(np.isfinite(x), axis=1)
    if good.sum() < 2:
        return math.nan, x[:0], 0, "fewer than 2 finite samples"
    i0, i1 = int(np.argmax(good)), int(len(good) - np.argmax(good[::-1]))
    t, x, good = t[i0:i1], x[i0:i1], good[i0:i1]
    n_filled = int((~good).sum())
    dt = np.diff(t)
    dt_med = float(np.median(dt))
    if n_filled == 0 and float(np.max(np.abs(dt - dt_med))) <= 0.01 * dt_med:
        return 1.0 / dt_med, x, 0, ""
    tu = t[0] + dt_med * np.arange(int(math.floor((t[-1] - t[0]) / dt_med + 1e-9)) + 1)
    xu = np.column_stack([np.interp(tu, t[good], x[good, k]) for k in range(x.shape[1])])
    return 1.0 / dt_med, xu, n_filled, ""


# =============================================================================== e_cen
def centering_error(f: Any, f_d: Any) -> MetricValue:
    """e_cen = mean over samples of ||f(t) - f_d(t)||_2 (px).

    ``f``: (T, 2) tip pixels; ``f_d``: (T, 2) or one (2,) desired pixel. Samples with a
    NaN (tip not visible) are left out; ``.n`` says how many were used.
    """
    fa = _as_2d(f, "f", 2)
    fd = _as_2d(f_d, "f_d", 2)
    if fd.shape[0] == 1:
        fd = np.broadcast_to(fd, fa.shape)
    if fd.shape != fa.shape:
        raise ValueError(f"f {fa.shape} and f_d {fd.shape} differ in length")
    if fa.shape[0] == 0:
        return _nan("no samples")
    e = np.linalg.norm(fa - fd, axis=1)
    ok = np.isfinite(e)
    if not ok.any():
        return _nan("no sample with both f and f_d finite")
    return MetricValue(float(e[ok].mean()), int(ok.sum()))


# =============================================================================== S (KLT)
class ShakingResult(tuple):
    """``S, s_t = image_shaking(...)`` unpacks as a pair.

    Attributes: ``S`` (px/frame, mean of s(t) over the frame pairs where it exists),
    ``s`` (len = number of frames - 1; NaN where no feature was tracked),
    ``n_tracked`` (features per pair), ``redetections``, ``reason`` (why S is NaN).
    """

    S: MetricValue
    s: np.ndarray
    n_tracked: np.ndarray
    redetections: int
    reason: str

    def __new__(cls, S: MetricValue, s: np.ndarray, n_tracked: np.ndarray, redetections: int,
                reason: str = "") -> "ShakingResult":
        obj = super().__new__(cls, (S, s))
        obj.S, obj.s, obj.n_tracked, obj.redetections, obj.reason = S, s, n_tracked, redetections, reason
        return obj

    def __getnewargs__(self):
        return (self.S, self.s, self.n_tracked, self.redetections, self.reason)


def _to_gray_u8(frame: Any) -> np.ndarray | None:
    """uint8 grey image, or None when the frame is unusable (empty, NaN, wrong shape)."""
    import cv2

    if frame is None:
        return None
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        if a.dtype != np.uint8:
            if not np.issubdtype(a.dtype, np.floating) or not np.all(np.isfinite(a)):
                return None
            a = np.clip(a * (255.0 if a.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
        a = cv2.cvtColor(np.ascontiguousarray(a[..., :3]), cv2.COLOR_RGB2GRAY)
    if a.ndim != 2 or a.shape[0] < 8 or a.shape[1] < 8:
        return None
    if a.dtype != np.uint8:
        if not np.issubdtype(a.dtype, np.number) or not np.all(np.isfinite(a)):
            return None
        scale = 255.0 if np.issubdtype(a.dtype, np.floating) and a.max() <= 1.0 else 1.0
        a = np.clip(a * scale, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def image_shaking(frames_gray: Iterable[Any], max_corners: int = 200, quality_level: float = 0.01,
                  min_distance: float = 7.0, min_features: int = 20, win_size: int = 21,
                  max_level: int = 3, fb_max_px: float = 1.0) -> ShakingResult:
    """Image shaking S (px/frame) by KLT, and the frame-wise s(t).

    Features are detected (cv2.goodFeaturesToTrack) in the first valid frame and
    tracked frame to frame with pyramidal Lucas-Kanade (cv2.calcOpticalFlowPyrLK);
    a feature counts only if LK reports it found and the backward track returns to
    within ``fb_max_px`` (drops features on occlusions/specular glints). s(t) is the
    median displacement of the features tracked from frame t-1 to t; S is the mean of
    s(t). When fewer than ``min_features`` remain, features are re-detected in the
    current frame. An invalid frame (None, NaN, wrong shape) gives NaN for the pairs
    it belongs to, and detection restarts at the next valid frame.

    ``frames_gray``: any iterable of HxW grey images (uint8, or float in [0, 1]);
    colour HxWx3 RGB is converted. Frames are consumed one at a time (a generator
    over a long bag is fine).
    """
    import cv2

    lk = dict(winSize=(win_size, win_size), maxLevel=max_level,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    s_list: list[float] = []
    n_list: list[int] = []
    prev: np.ndarray | None = None
    pts: np.ndarray | None = None
    redetections = -1
    n_frames = 0

    def detect(img: np.ndarray) -> np.ndarray | None:
        p = cv2.goodFeaturesToTrack(img, maxCorners=max_corners, qualityLevel=quality_level,
                                    minDistance=min_distance, blockSize=7)
        return p.astype(np.float32) if p is not None and len(p) else None

    for frame in frames_gray:
        n_frames += 1
        img = _to_gray_u8(frame)
        if n_frames > 1:
            if img is None or prev is None or pts is None or img.shape != prev.shape:
                s_list.append(math.nan)
                n_list.append(0)
            else:
                nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, img, pts, None, **lk)
                ok = st.reshape(-1) == 1
                if fb_max_px > 0 and ok.any():
                    back, st2, _ = cv2.calcOpticalFlowPyrLK(img, prev, nxt, None, **lk)
                    fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
                    ok &= (st2.reshape(-1) == 1) & (fb <= fb_max_px)
                d = np.linalg.norm((nxt - pts).reshape(-1, 2)[ok], axis=1)
                s_list.append(float(np.median(d)) if d.size else math.nan)
                n_list.append(int(d.size))
                pts = nxt[ok].reshape(-1, 1, 2) if ok.any() else None
        if img is None:
            prev, pts = None, None
            continue
        if pts is None or len(pts) < min_features or prev is None or prev.shape != img.shape:
            pts = detect(img)
            redetections += 1
        prev = img

    s = np.asarray(s_list, dtype=float)
    n_tracked = np.asarray(n_list, dtype=int)
    redetections = max(0, redetections)
    if n_frames < 2:
        return ShakingResult(_nan("fewer than 2 frames"), s, n_tracked, redetections,
                             "fewer than 2 frames")
    ok = np.isfinite(s)
    if not ok.any():
        why = "no feature could be tracked between any two frames"
        return ShakingResult(_nan(why), s, n_tracked, redetections, why)
    return ShakingResult(MetricValue(float(s[ok].mean()), int(ok.sum())), s, n_tracked,
                         redetections, "")


# =============================================================================== time to target
def time_to_target(t: Any, err_px: Any, threshold_px: float, hold_s: float,
                   t0: float | None = None) -> MetricValue:
    """delta t_target: time from ``t0`` (default t[0]) until the error enters and stays
    below ``threshold_px`` for at least ``hold_s`` seconds.

    Returns the entry time (not entry + hold). "Stays" is judged on the samples: all
    samples from entry to entry + hold_s are below the threshold and the record
    reaches entry + hold_s. NaN error samples (tip lost) count as not on target.
    NaN with a reason if that never happens.
    """
    ta = _as_1d(t, "t")
    ea = _as_1d(err_px, "err_px")
    _check_time(ta, ea.shape[0])
    if not (math.isfinite(threshold_px) and math.isfinite(hold_s)) or hold_s < 0:
        raise ValueError("threshold_px must be finite and hold_s finite and >= 0")
    if ta.size == 0:
        return _nan("no samples")
    start = ta[0] if t0 is None else float(t0)
    under = np.where(np.isfinite(ea), ea < threshold_px, False)
    if not under.any():
        return _nan(f"error never below {threshold_px} px", ta.size)
    # runs of consecutive samples under the threshold
    edges = np.diff(np.r_[0, under.astype(np.int8), 0])
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    for i, j in zip(starts, ends):
        if ta[i] < start:
            # a run that began before t0 counts from the first sample at/after t0
            k = int(np.searchsorted(ta, start))
            if k > j:
                continue
            i = k
        if ta[j] - ta[i] >= hold_s - 1e-12:
            return MetricValue(float(ta[i] - start), ta.size)
    return _nan(f"error below {threshold_px} px but never for {hold_s} s"
                " (or the record ended first)", ta.size)


# =============================================================================== e_depth
@dataclass
class DepthError(_Result):
    abs: MetricValue       # e_depth: mean |lambda - lambda_d| (dimensionless)
    rel: MetricValue       # relative: mean |lambda - lambda_d| / (lambda_d + eps)
    mm: MetricValue        # mean |lambda - lambda_d| x scope length, mm (NaN without length)
    n: int
    reason: str = ""


def depth_error(lam: Any, lam_d: Any, eps: float = 1e-6,
                scope_length_m: float | None = None) -> DepthError:
    """Working-distance stability on the penetration ratio lambda.

    e_depth = mean |lambda - lambda_d|, relative = mean |lambda - lambda_d| /
    (lambda_d + eps). ``lam_d`` may be one value. With ``scope_length_m`` the absolute
    error is also given in mm along the shaft (|d lambda| x L). NaN samples skipped.
    """
    la = _as_1d(lam, "lam")
    ld = _as_1d(lam_d, "lam_d")
    if ld.size == 1:
        ld = np.full_like(la, ld[0])
    if ld.shape != la.shape:
        raise ValueError(f"lam ({la.size}) and lam_d ({ld.size}) differ in length")
    d = np.abs(la - ld)
    ok = np.isfinite(d)
    if not ok.any():
        why = "no sample with both lambda and lambda_d finite"
        return DepthError(_nan(why), _nan(why), _nan(why), 0, why)
    n = int(ok.sum())
    rel = d[ok] / (ld[ok] + eps)
    mm = (MetricValue(float(d[ok].mean() * scope_length_m * 1e3), n) if scope_length_m
          else _nan("scope length not given", n))
    return DepthError(MetricValue(float(d[ok].mean()), n), MetricValue(float(rel.mean()), n), mm, n)


# =============================================================================== R
@dataclass
class HighFrequencyRatio(_Result):
    paper: np.ndarray          # (3,) R_i exactly as printed (denominator includes k = 0)
    mean_removed: np.ndarray   # (3,) the same with each axis' mean removed first
    f_cut: float
    fs: float                  # Hz, sampling rate used
    n: int                     # samples used
    n_filled: int              # interior NaN samples filled by interpolation
    spectrum: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    # (f, power): one-sided frequencies and |M(k)|^2 summed over the axes, mean removed
    reason: str = ""


def high_frequency_ratio(t: Any, xyz: Any, f_cut: float = 4.0) -> HighFrequencyRatio:
    """High-frequency energy ratio R = [R_x, R_y, R_z] of a trajectory (>= f_cut Hz).

    R_i = sum_{|f_k| >= f_cut} |M_i(k)|^2 / sum_{k=0}^{N-1} |M_i(k)|^2, M_i = DFT of
    axis i over both halves of the spectrum (see the module notes). ``paper``: as
    printed; ``mean_removed``: m_i - mean(m_i) first (DC bin zero). An axis that does
    not move at all has R = NaN in ``mean_removed`` (0/0).
    """
    ta = _as_1d(t, "t")
    xa = _as_2d(xyz, "xyz")
    _check_time(ta, xa.shape[0])
    nan3 = np.full(xa.shape[1], math.nan)

    def fail(why: str, fs: float = math.nan, n: int = 0) -> HighFrequencyRatio:
        return HighFrequencyRatio(nan3.copy(), nan3.copy(), f_cut, fs, n, 0, None, why)

    if xa.shape[0] < 8:
        return fail("fewer than 8 samples")
    fs, xu, n_filled, why = _uniform(ta, xa)
    if why:
        return fail(why)
    n = xu.shape[0]
    if n < 8:
        return fail("fewer than 8 usable samples", fs, n)
    if f_cut > fs / 2.0:
        return fail(f"f_cut {f_cut} Hz is above the Nyquist frequency {fs / 2:.3g} Hz", fs, n)
    if n / fs < 2.0 / f_cut:
        return fail(f"record ({n / fs:.3g} s) shorter than two periods of f_cut", fs, n)
    k = np.arange(n)
    fk = np.where(k <= n // 2, k, k - n) * fs / n
    high = np.abs(fk) >= f_cut - 1e-9 * fs

    def ratio(m: np.ndarray) -> np.ndarray:
        P = np.abs(np.fft.fft(m, axis=0)) ** 2
        tot = P.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(tot > 0, P[high].sum(axis=0) / tot, math.nan)

    xm = xu - xu.mean(axis=0)
    P1 = np.abs(np.fft.rfft(xm, axis=0)) ** 2
    spec = (np.fft.rfftfreq(n, 1.0 / fs), P1.sum(axis=1))
    return HighFrequencyRatio(ratio(xu), ratio(xm), f_cut, fs, n, n_filled, spec)


# =============================================================================== J
@dataclass
class PoseJitter(_Result):
    J: MetricValue             # m/s: sqrt(mean ||v_jit||^2) (RMS, the text's definition)
    J_printed: MetricValue     # sqrt(mean ||v_jit||) (the printed formula, for comparison)
    per_axis_rms: np.ndarray   # (D,) RMS of v_jit per axis
    cutoff_hz: float
    fs: float
    n: int
    n_filled: int
    reason: str = ""

    def __float__(self) -> float:
        return float(self.J)


def pose_jitter(t: Any, xyz: Any = None, velocity: Any = None, cutoff_hz: float = 2.0,
                order: int = 4) -> PoseJitter:
    """Pose jitter J: RMS of the high-frequency part of the camera velocity (m/s).

    Give positions ``xyz`` (N, 3) (velocity by central finite differences) or
    ``velocity`` (N, 3) directly. v_low = zero-phase Butterworth low-pass of order
    ``order`` at ``cutoff_hz`` (default 2 Hz; scipy.signal.butter + filtfilt, applied
    forward and backward so it adds no lag); v_jit = v - v_low;
    J = sqrt(mean_t ||v_jit(t)||^2). ``float(result)`` is J.
    """
    from scipy.signal import butter, filtfilt

    if (xyz is None) == (velocity is None):
        raise ValueError("give exactly one of xyz (positions) or velocity")
    ta = _as_1d(t, "t")
    a = _as_2d(xyz if xyz is not None else velocity, "xyz" if xyz is not None else "velocity")
    _check_time(ta, a.shape[0])
    if not (cutoff_hz > 0 and math.isfinite(cutoff_hz)):
        raise ValueError("cutoff_hz must be a positive number")
    D = a.shape[1]

    def fail(why: str, fs: float = math.nan, n: int = 0) -> PoseJitter:
        return PoseJitter(_nan(why, n), _nan(why, n), np.full(D, math.nan), cutoff_hz, fs, n, 0, why)

    if a.shape[0] < 3:
        return fail("fewer than 3 samples")
    fs, au, n_filled, why = _uniform(ta, a)
    if why:
        return fail(why)
    n = au.shape[0]
    if cutoff_hz >= fs / 2.0:
        return fail(f"cut-off {cutoff_hz} Hz is not below the Nyquist frequency {fs / 2:.3g} Hz", fs, n)
    v = np.gradient(au, 1.0 / fs, axis=0) if xyz is not None else au
    b, a_f = butter(order, cutoff_hz / (fs / 2.0))
    padlen = 3 * max(len(a_f), len(b))
    if n <= padlen:
        return fail(f"{n} samples: the zero-phase filter needs more than {padlen}", fs, n)
    v_low = filtfilt(b, a_f, v, axis=0)
    vj = v - v_low
    sq = np.sum(vj ** 2, axis=1)
    return PoseJitter(MetricValue(float(np.sqrt(sq.mean())), n),
                      MetricValue(float(np.sqrt(np.sqrt(sq).mean())), n),
                      np.sqrt(np.mean(vj ** 2, axis=0)), cutoff_hz, fs, n, n_filled)


# =============================================================================== RCM, in view
@dataclass
class RcmErrorStats(_Result):
    mean: MetricValue      # mm
    max: MetricValue       # mm
    rms: MetricValue       # mm
    p95: MetricValue       # mm
    n: int
    reason: str = ""


def rcm_error_stats(err_mm: Any) -> RcmErrorStats:
    """Mean, max, RMS and 95th percentile of the RCM (trocar) error in mm; NaN skipped."""
    e = _as_1d(err_mm, "err_mm")
    ok = np.isfinite(e)
    if not ok.any():
        why = "no finite RCM error sample"
        return RcmErrorStats(_nan(why), _nan(why), _nan(why), _nan(why), 0, why)
    v = np.abs(e[ok])
    n = int(ok.sum())
    return RcmErrorStats(MetricValue(float(v.mean()), n), MetricValue(float(v.max()), n),
                         MetricValue(float(np.sqrt(np.mean(v ** 2))), n),
                         MetricValue(float(np.percentile(v, 95)), n), n)


def fraction_in_view(visible: Any) -> MetricValue:
    """Fraction of samples with the tip in view. Booleans or 0/1; NaN = unknown, skipped."""
    v = _as_1d(np.asarray(visible, dtype=float), "visible")
    ok = np.isfinite(v)
    if not ok.any():
        return _nan("no sample with a known visibility")
    return MetricValue(float(np.mean(v[ok] != 0)), int(ok.sum()))
