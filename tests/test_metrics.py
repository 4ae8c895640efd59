"""Closed-loop metrics (offline/metrics.py) on synthetic signals with known answers."""
from __future__ import annotations

import math
import pickle

import cv2
import numpy as np
import pytest

from offline import metrics as M

pytestmark = pytest.mark.timeout(60)


# ----------------------------------------------------------------------------- e_cen
def test_centering_error_known_value_and_nan_gaps():
    f = np.array([[3.0, 4.0], [0.0, 0.0], [np.nan, np.nan], [6.0, 8.0]])
    e = M.centering_error(f, [0.0, 0.0])
    assert e == pytest.approx((5.0 + 0.0 + 10.0) / 3)
    assert e.n == 3 and e.reason == ""
    fd = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [6.0, 8.0]])
    assert M.centering_error(f, fd) == pytest.approx(5.0 / 3)


def test_centering_error_no_valid_samples_is_nan_with_reason():
    e = M.centering_error(np.full((5, 2), np.nan), [320, 240])
    assert math.isnan(e) and e.reason
    e0 = M.centering_error(np.zeros((0, 2)), [320, 240])
    assert math.isnan(e0) and e0.reason


def test_centering_error_bad_shapes_raise():
    with pytest.raises(ValueError):
        M.centering_error(np.zeros((5, 3)), [0, 0])
    with pytest.raises(ValueError):
        M.centering_error(np.zeros((5, 2)), np.zeros((4, 2)))


# ----------------------------------------------------------------------------- S (KLT)
def _texture(h=240, w=320, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    return img.astype(np.uint8)


def test_image_shaking_rolled_texture_gives_shift_per_frame():
    base = _texture()
    frames = [np.roll(base, 2 * k, axis=1) for k in range(12)]         # 2 px / frame
    S, s_t = M.image_shaking(frames)
    assert S == pytest.approx(2.0, abs=0.05)
    assert len(s_t) == 11 and np.all(np.abs(s_t - 2.0) < 0.1)
    diag = [np.roll(np.roll(base, 3 * k, axis=0), 4 * k, axis=1) for k in range(8)]
    S2, _ = M.image_shaking(diag)                                      # 5 px / frame
    assert S2 == pytest.approx(5.0, abs=0.1)


def test_image_shaking_static_is_zero_and_result_details():
    base = _texture(seed=1)
    res = M.image_shaking([base] * 6)
    assert res.S == pytest.approx(0.0, abs=1e-3)
    assert res.redetections == 0 and np.all(res.n_tracked >= 20)
    pickle.loads(pickle.dumps(res))


def test_image_shaking_handles_invalid_frames_and_generators():
    base = _texture(seed=2)
    nanf = np.full(base.shape, np.nan, np.float32)

    def gen():
        for k in range(10):
            if k == 4:
                yield nanf
            elif k == 6:
                yield None
            else:
                yield np.roll(base, k, axis=0)
    S, s_t = M.image_shaking(gen())
    assert len(s_t) == 9
    assert np.isnan(s_t[3]) and np.isnan(s_t[4]) and np.isnan(s_t[5]) and np.isnan(s_t[6])
    assert S == pytest.approx(1.0, abs=0.05)


def test_image_shaking_too_short_or_featureless_is_nan():
    r1 = M.image_shaking([_texture()])
    assert math.isnan(r1.S) and r1.reason
    r0 = M.image_shaking([])
    assert math.isnan(r0.S)
    flat = np.full((120, 160), 90, np.uint8)
    rf = M.image_shaking([flat] * 5)
    assert math.isnan(rf.S) and "no feature" in rf.reason


def test_image_shaking_accepts_colour_and_float_frames():
    base = _texture(seed=3)
    rgb = [np.repeat(np.roll(base, 2 * k, axis=1)[..., None], 3, axis=2) for k in range(5)]
    assert M.image_shaking(rgb).S == pytest.approx(2.0, abs=0.05)
    fl = [np.roll(base, 2 * k, axis=1).astype(np.float32) / 255.0 for k in range(5)]
    assert M.image_shaking(fl).S == pytest.approx(2.0, abs=0.05)


# ----------------------------------------------------------------------------- time to target
def test_time_to_target_step_response():
    t = np.arange(0, 10, 0.01)
    err = 100.0 * np.exp(-t / 1.0)                   # first order, tau = 1 s
    # enters 10 px at t = ln(10) = 2.3026 s and stays
    v = M.time_to_target(t, err, threshold_px=10.0, hold_s=0.5)
    assert v == pytest.approx(math.log(10.0), abs=0.011)
    # with an overshoot that leaves the band briefly, the hold requirement matters
    err2 = np.abs(100.0 * np.exp(-t / 0.5) * np.cos(2 * np.pi * 0.5 * t))
    v_short = M.time_to_target(t, err2, 10.0, 0.0)
    v_hold = M.time_to_target(t, err2, 10.0, 1.0)
    assert v_hold > v_short
    assert np.all(err2[(t >= v_hold) & (t <= v_hold + 1.0)] < 10.0)
    assert np.any(err2[t < v_hold] >= 10.0)


def test_time_to_target_never_and_nan_and_t0():
    t = np.linspace(0, 5, 501)
    v = M.time_to_target(t, np.full_like(t, 50.0), 10.0, 0.5)
    assert math.isnan(v) and "never" in v.reason
    err = np.where(t < 2.0, 50.0, 1.0)
    err[(t > 2.255) & (t < 2.345)] = np.nan           # tip lost 2.26-2.34: breaks the hold
    assert M.time_to_target(t, err, 10.0, 0.5) == pytest.approx(2.35, abs=1e-6)
    assert M.time_to_target(t, err, 10.0, 0.2) == pytest.approx(2.0, abs=1e-6)
    assert M.time_to_target(t, err, 10.0, 0.2, t0=1.0) == pytest.approx(1.0, abs=1e-6)
    assert M.time_to_target(t, err, 10.0, 0.1, t0=2.1) == pytest.approx(0.0, abs=1e-6)
    assert M.time_to_target(t, err, 10.0, 0.2, t0=2.1) == pytest.approx(0.25, abs=1e-6)
    # the record ends before the hold is complete
    v2 = M.time_to_target(t, np.where(t < 4.8, 50.0, 1.0), 10.0, 0.5)
    assert math.isnan(v2) and v2.reason


def test_time_to_target_bad_input_raises():
    with pytest.raises(ValueError):
        M.time_to_target([0, 1, 0.5], [1, 2, 3], 5, 0.1)
    with pytest.raises(ValueError):
        M.time_to_target([0, 1], [1, 2, 3], 5, 0.1)
    with pytest.raises(ValueError):
        M.time_to_target([0, 1], [1, 2], 5, -1)


# ----------------------------------------------------------------------------- e_depth
def test_depth_error_known_values():
    lam = np.array([0.55, 0.60, 0.50, np.nan])
    d = M.depth_error(lam, 0.55, eps=0.0, scope_length_m=0.38)
    assert d.abs == pytest.approx(0.1 / 3)
    assert d["rel"] == pytest.approx((0.05 / 0.55 * 2) / 3)
    assert d.mm == pytest.approx(0.1 / 3 * 380.0)
    assert d.n == 3
    d2 = M.depth_error([0.5], [0.5])
    assert d2.abs == 0.0 and math.isnan(d2.mm) and d2.mm.reason
    d3 = M.depth_error([np.nan], [0.5])
    assert math.isnan(d3.abs) and d3.reason
    with pytest.raises(ValueError):
        M.depth_error([0.5, 0.6], [0.5, 0.5, 0.5])


# ----------------------------------------------------------------------------- R
def _sines(fs=100.0, T=10.0, a1=2e-3, a6=0.5e-3, offset=(0.5, -0.2, 0.3)):
    t = np.arange(0, T, 1.0 / fs)
    base = a1 * np.sin(2 * np.pi * 1.0 * t) + a6 * np.sin(2 * np.pi * 6.0 * t)
    xyz = np.column_stack([o + base for o in offset])
    return t, xyz


def test_high_frequency_ratio_1hz_plus_6hz():
    a1, a6, off = 2e-3, 0.5e-3, (0.5, -0.2, 0.3)
    t, xyz = _sines(a1=a1, a6=a6, offset=off)
    r = M.high_frequency_ratio(t, xyz, f_cut=4.0)
    expect_mr = a6 ** 2 / (a1 ** 2 + a6 ** 2)
    np.testing.assert_allclose(r.mean_removed, expect_mr, rtol=1e-9)
    # as printed: the k = 0 bin (N * mean) is in the denominator
    expect_paper = [(a6 ** 2 / 2) / (o ** 2 + a1 ** 2 / 2 + a6 ** 2 / 2) for o in off]
    np.testing.assert_allclose(r["paper"], expect_paper, rtol=1e-9)
    assert r.paper[0] < 1e-5 < r.mean_removed[0]
    assert r.fs == pytest.approx(100.0) and r.n == len(t)
    f, p = r.spectrum
    assert f[np.argmax(p)] == pytest.approx(1.0)
    # one-sided, computed consistently, gives the same ratio
    P = np.abs(np.fft.rfft(xyz[:, 0] - xyz[:, 0].mean())) ** 2
    w = np.ones_like(P)
    w[1:-1] = 2.0                                   # N even: DC and Nyquist once
    fr = np.fft.rfftfreq(len(t), 0.01)
    assert (w * P)[fr >= 4].sum() / (w * P).sum() == pytest.approx(r.mean_removed[0], rel=1e-9)


def test_high_frequency_ratio_nonuniform_and_gaps():
    t, xyz = _sines()
    rng = np.random.default_rng(0)
    tj = t + rng.uniform(-1e-3, 1e-3, t.size)          # jittered stamps: resampled
    xyz2 = xyz.copy()
    xyz2[200:203] = np.nan                              # short gap: interpolated
    r = M.high_frequency_ratio(tj, xyz2)
    assert r.n_filled == 3
    np.testing.assert_allclose(r.mean_removed, 0.5e-3 ** 2 / (2e-3 ** 2 + 0.5e-3 ** 2), rtol=0.05)


def test_high_frequency_ratio_degenerate_inputs():
    t = np.arange(5) * 0.01
    r = M.high_frequency_ratio(t, np.zeros((5, 3)))
    assert np.all(np.isnan(r.paper)) and r.reason
    t = np.arange(100) * 0.2                               # 5 Hz: Nyquist 2.5 < 4
    r = M.high_frequency_ratio(t, np.ones((100, 3)))
    assert np.all(np.isnan(r.mean_removed)) and "Nyquist" in r.reason
    t = np.arange(200) * 0.01
    r = M.high_frequency_ratio(t, np.ones((200, 3)))        # no motion at all
    assert np.all(np.isnan(r.mean_removed)) and np.all(r.paper == 0.0)
    r = M.high_frequency_ratio(t, np.full((200, 3), np.nan))
    assert np.all(np.isnan(r.paper)) and r.reason
    with pytest.raises(ValueError):
        M.high_frequency_ratio(t[::-1], np.ones((200, 3)))


# ----------------------------------------------------------------------------- J
def test_pose_jitter_known_high_frequency_velocity():
    fs, T = 500.0, 20.0
    t = np.arange(0, T, 1 / fs)
    A, B, fh = 5e-3, 1e-3, 10.0
    w0, wh = 2 * np.pi * 0.2, 2 * np.pi * fh
    # position whose velocity is A cos(w0 t) + B cos(wh t) on every axis
    pos = A / w0 * np.sin(w0 * t) + B / wh * np.sin(wh * t)
    xyz = np.column_stack([pos, pos, pos]) + [0.6, 0.0, 0.1]
    j = M.pose_jitter(t, xyz)
    expect = B * math.sqrt(3 / 2)                     # RMS of the 10 Hz part, 3 axes
    assert j.J == pytest.approx(expect, rel=0.02)
    assert float(j) == pytest.approx(expect, rel=0.02)
    np.testing.assert_allclose(j.per_axis_rms, B / math.sqrt(2), rtol=0.02)
    vel = np.column_stack([A * np.cos(w0 * t) + B * np.cos(wh * t)] * 3)
    jv = M.pose_jitter(t, velocity=vel)
    assert jv.J == pytest.approx(expect, rel=0.02)
    # the printed formula's value is reported beside it, not instead of it
    assert jv.J_printed != pytest.approx(jv.J, rel=0.1)


def test_pose_jitter_white_velocity_noise():
    fs = 200.0
    t = np.arange(0, 60, 1 / fs)
    sigma = 2e-3
    rng = np.random.default_rng(3)
    v = rng.normal(0, sigma, (t.size, 3))
    j = M.pose_jitter(t, velocity=v, cutoff_hz=2.0)
    # white noise: the part above 2 Hz of a 100 Hz band keeps ~98 % of the power
    assert j.J == pytest.approx(sigma * math.sqrt(3 * (1 - 2.0 / 100.0)), rel=0.03)


def test_pose_jitter_smooth_motion_is_near_zero_and_degenerate_inputs():
    t = np.arange(0, 10, 0.01)
    xyz = np.column_stack([0.01 * np.sin(2 * np.pi * 0.1 * t)] * 3)
    assert M.pose_jitter(t, xyz).J < 1e-5
    short = M.pose_jitter(t[:10], xyz[:10])
    assert math.isnan(short.J) and short.reason
    assert math.isnan(M.pose_jitter(t[:2], xyz[:2]).J)
    slow = M.pose_jitter(np.arange(100) * 0.5, np.zeros((100, 3)))   # 2 Hz sampling
    assert math.isnan(slow.J) and "Nyquist" in slow.reason
    with pytest.raises(ValueError):
        M.pose_jitter(t, xyz, velocity=xyz)
    with pytest.raises(ValueError):
        M.pose_jitter(t, xyz, cutoff_hz=0.0)


# ----------------------------------------------------------------------------- RCM, in view
def test_rcm_error_stats_and_fraction_in_view():
    r = M.rcm_error_stats([0.1, 0.3, np.nan, 0.2])
    assert r.mean == pytest.approx(0.2) and r["max"] == pytest.approx(0.3) and r.n == 3
    assert set(dict(r)) >= {"mean", "max", "rms", "p95"}
    e = M.rcm_error_stats([np.nan])
    assert math.isnan(e.mean) and e.reason
    assert M.fraction_in_view([True, False, True, True]) == pytest.approx(0.75)
    assert M.fraction_in_view([1, 0, np.nan]) == pytest.approx(0.5)
    f = M.fraction_in_view([])
    assert math.isnan(f) and f.reason


def test_metric_value_is_a_float():
    v = M.centering_error([[3, 4]], [0, 0])
    assert isinstance(v, float) and v + 1 == 6.0 and f"{v:.1f}" == "5.0"
    assert pickle.loads(pickle.dumps(v)).n == 1
