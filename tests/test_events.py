"""Offline event parser (offline/events): detectors, evaluation math, bags end to end, real data."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from offline.events import evaluate as ev
from offline.events.contamination import detect_contamination
from offline.events.depth import detect_depth
from offline.events.interaction import detect_interaction
from offline.events.parse import detect_events
from offline.events.intervals import bridge, hysteresis, runs, tiou
from offline.events.params import (ContaminationParams, DepthParams, EventParams, InteractionParams,
                                   VisibilityParams)
from offline.events.representation import FEATURE_NAMES, STATE_DIM, Event, normalize, type_mask
from offline.events.visibility import detect_visibility, visibility_score
from lapcam_nodes.core.view_quality import ViewQualityParams

FPS = 30.0


def _t(duration: float = 10.0, fps: float = FPS) -> np.ndarray:
    return np.arange(int(round(duration * fps)) + 1) / fps


def _box(t: np.ndarray, a: float, b: float, hi: float, lo: float = 0.0) -> np.ndarray:
    return np.where((t >= a - 1e-9) & (t <= b + 1e-9), hi, lo)


# ------------------------------------------------------------------ interval helpers
def test_interval_helpers():
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    x = np.array([0, 3, 1.5, 1.5, 0.5, 3, 0])
    assert hysteresis(x, 2.0, 1.0).tolist() == [False, True, True, True, False, True, False]
    assert hysteresis(-x, -2.0, -1.0, below=True).tolist() == [False, True, True, True, False, True, False]
    t = np.arange(10) * 0.1
    assert bridge([(0, 2), (4, 6), (9, 10)], t, 0.3) == [(0, 6), (9, 10)]
    assert tiou((0, 2), (1, 3)) == pytest.approx(1 / 3)
    assert tiou((0, 1), (2, 3)) == 0.0


# ------------------------------------------------------------------ detectors on synthetic signals
def test_interaction_exact_and_bridged():
    t = _t(10)
    speed = np.full(t.size, 50.0)
    vis = np.ones(t.size, bool)
    sdef = _box(t, 2.0, 4.0, 5.0, 0.5)
    got = detect_interaction(t, sdef, speed, vis, InteractionParams())
    assert len(got) == 1 and tiou(got[0][:2], (2.0, 4.0)) == pytest.approx(1.0)
    assert got[0][:2] == pytest.approx((2.0, 4.0))
    # a 0.3 s stasis inside one manipulation is bridged; a 0.4 s contact is too short (T_min)
    sdef2 = _box(t, 2.0, 3.0, 5.0, 0.5) + _box(t, 3.3, 4.5, 4.5) + _box(t, 7.0, 7.4, 5.0)
    got = detect_interaction(t, sdef2, speed, vis, InteractionParams(bridge_s=0.5))
    assert [g[:2] for g in got] == [pytest.approx((2.0, 4.5))]
    assert len(detect_interaction(t, sdef2, speed, vis, InteractionParams(bridge_s=0.0))) == 2
    # no kinematic intent (tool still): no event; no tip visible: no event
    assert detect_interaction(t, sdef, np.zeros(t.size), vis) == []
    assert detect_interaction(t, sdef, speed, np.zeros(t.size, bool)) == []
    # below the energy threshold: no event
    assert detect_interaction(t, _box(t, 2.0, 2.7, 2.5, 0.5), speed, vis,
                              InteractionParams(energy_min=2.0)) == []


def test_depth_exact_advance_retreat_and_delta_min():
    t = _t(12)
    lz = np.interp(t, [0, 3, 5, 8, 9, 12], [0, 0, math.log(0.6), math.log(0.6), 0.0, 0.0])
    got = detect_depth(t, lz, DepthParams())
    assert [(g[2]) for g in got] == ["advance", "retreat"]
    assert got[0][:2] == pytest.approx((3.0, 5.0))
    assert got[1][:2] == pytest.approx((8.0, 9.0))
    assert tiou(got[0][:2], (3.0, 5.0)) == pytest.approx(1.0)
    # a 5 % drift is below Delta_min = 0.08 median(z): no event, even though it is fast enough
    small = np.interp(t, [0, 3, 3.5, 12], [0, 0, math.log(0.95), math.log(0.95)])
    assert detect_depth(t, small) == []


def test_depth_relief_rule_needs_duration_without_axial_travel():
    t = _t(12)
    z = np.interp(t, [0, 3, 3.8, 6, 8.5, 12], [0.08, 0.08, 0.068, 0.068, 0.08, 0.08])   # -15 % in 0.8 s, back in 2.5 s
    lz = np.log(z)
    p = DepthParams()
    assert p.relief_t_min_s == pytest.approx(1.0) and p.relief_axial_frac == pytest.approx(0.3)
    assert [g[2] for g in detect_depth(t, lz, p)] == ["advance", "retreat"]       # no joint states: both
    still = np.zeros_like(t)                         # the scope did not travel along its axis
    got = detect_depth(t, lz, p, axial=still)
    assert [g[2] for g in got] == ["retreat"] and got[0][:2] == pytest.approx((6.0, 8.5), abs=0.07)   # within a frame
    travel = 0.08 - z                                 # the scope's own advance explains the change
    assert [g[2] for g in detect_depth(t, lz, p, axial=travel)] == ["advance", "retreat"]
    assert [g[2] for g in detect_depth(t, lz, DepthParams(relief_t_min_s=0.0), axial=still)] == ["advance", "retreat"]


def test_visibility_exact_and_t_min():
    t = _t(12)
    v = _box(t, 5.0, 7.0, 0.4, 1.0)
    v = np.minimum(v, _box(t, 9.0, 9.3, 0.3, 1.0))         # 0.3 s dip: shorter than T_min
    got = detect_visibility(t, v, VisibilityParams())
    assert len(got) == 1
    assert got[0][:2] == pytest.approx((5.0, 7.0)) and got[0][2] == "mild"
    got = detect_visibility(t, np.minimum(v, _box(t, 2.0, 3.0, 0.2, 1.0)))
    assert [g[2] for g in got] == ["severe", "mild"]
    # frames inside a contamination event are not smoke
    excl = (t >= 4.0) & (t <= 8.0)
    assert detect_visibility(t, v, exclude=excl) == []


def test_contamination_exact_and_lag_correction():
    t = _t(10)
    vq = ViewQualityParams()
    s = _box(t, 3.0, 6.0, 0.2, 0.02)
    got = detect_contamination(t, s, vq, ContaminationParams(onset_lag_correction=False))
    assert got[0][:2] == pytest.approx((3.0, 6.0))
    got = detect_contamination(t, s, vq, ContaminationParams())
    lag_on, lag_off = vq.tau_persist * vq.persist_window_s, (1 - vq.tau_persist) * vq.persist_window_s
    assert got[0][:2] == pytest.approx((3.0 - lag_on, 6.0 - lag_off))
    # hysteresis: a dip between tau_cont_exit and tau_cont does not end the event
    s2 = s.copy()
    s2[(t > 4.0) & (t < 4.5)] = 0.10
    assert len(detect_contamination(t, s2, vq)) == 1
    assert detect_contamination(t, _box(t, 3.0, 6.0, 0.11, 0.02), vq) == []


def test_withdrawal_links_contamination_to_cleaning():
    from offline.events.contamination import detect_withdrawals, link_withdrawals

    t = _t(30)
    bright = _box(t, 14.0, 19.0, 15.0, 150.0)                 # scope out (dark) 14-19 s
    w = detect_withdrawals(t, bright, ContaminationParams())
    assert w == [pytest.approx((14.0, 19.0))]
    rate = _box(t, 12.0, 13.9, 0.4, 0.0)                       # backing out 12-13.9 s
    p = ContaminationParams(reaction_s=0.8, link_s=3.0)
    # no S_cont evidence: the cleaning alone is the event, from the splatter (reaction before
    # the backing-out motion) to the restored view
    got = link_withdrawals([], w, p, t, rate)
    assert got == [(pytest.approx(12.0 - 0.8), pytest.approx(19.0), "cleaning")]
    # S_cont evidence shortly before: it sets the start; far earlier evidence is not linked
    got = link_withdrawals([(10.5, 13.0, "lens"), (2.0, 3.0, "lens")], w, p, t, rate)
    assert got[0] == (pytest.approx(10.5), pytest.approx(19.0), "lens+cleaning")
    assert len(got) == 1                                       # require_withdrawal drops the other
    got = link_withdrawals([(2.0, 3.0, "lens")], w, ContaminationParams(require_withdrawal=False), t, rate)
    assert (2.0, 3.0, "lens") in got and len(got) == 2
    # a smoke-like (desaturated) S_cont event without a withdrawal is vetoed
    sat = _box(t, 2.0, 3.0, 0.5, 1.0)
    got = link_withdrawals([(2.0, 3.0, "lens")], [], ContaminationParams(require_withdrawal=False), t, rate, sat)
    assert got == []


def _rot_y(th: float) -> np.ndarray:
    return np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])


def test_plane_parallax_recovers_centre_depth():
    """Exact flow of a slanted plane under a known pivot-like motion: rho at the centre."""
    from offline.events.kinematic_depth import parallax_rel_sd, plane_parallax, scale_K

    K = np.array([[222.0, 0, 170.0], [0, 222.0, 128.0], [0, 0, 1]])
    gx, gy = np.meshgrid(np.arange(10, 340, 8.0), np.arange(10, 250, 8.0))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    x = (pts[:, 0] - 170.0) / 222.0
    y = (pts[:, 1] - 128.0) / 222.0
    z_c = 0.07
    rho = 1.0 / z_c + 3.0 * x - 2.0 * y                    # a slanted plane: 1/Z affine in x, y
    X1 = np.column_stack([x, y, np.ones_like(x)]) / rho[:, None]
    R21 = _rot_y(0.01)
    t21 = np.array([-0.0012, 0.0003, 0.0004])              # the lens swings with the rotation
    X2 = X1 @ R21.T + t21
    uv2 = (X2 / X2[:, 2:3]) @ K.T
    flow = uv2[:, :2] - pts
    fit = plane_parallax(pts, flow, K, R21, t21)
    assert fit.rho == pytest.approx(1.0 / z_c, rel=0.02) and fit.n > 0.9 * len(pts)
    assert fit.parallax_px > 1.0
    assert parallax_rel_sd(np.array([3.0]))[0] == pytest.approx(math.hypot(0.1, 0.03))
    # instruments in front of the tissue (a blob of much nearer points) are trimmed
    near = np.hypot(pts[:, 0] - 170, pts[:, 1] - 128) < 30
    X1b = X1.copy()
    X1b[near] *= 0.4
    uv2b = ((X1b @ R21.T + t21) / (X1b @ R21.T + t21)[:, 2:3]) @ K.T
    fit_b = plane_parallax(pts, uv2b[:, :2] - pts, K, R21, t21)
    assert fit_b.rho == pytest.approx(1.0 / z_c, rel=0.05)
    # sideways over the slant (no rotation): frame 2's centre sees the plane at (1 - 3 d) / a
    d = 0.002
    X2s = X1 - np.array([d, 0.0, 0.0])
    fit_s = plane_parallax(pts, ((X2s / X2s[:, 2:3]) @ K.T)[:, :2] - pts, K, np.eye(3), np.array([-d, 0.0, 0.0]))
    assert fit_s.dz_next == pytest.approx((1 - 3.0 * d) * z_c - z_c, rel=0.02)
    # no translation: no parallax, no measurement; too few points: none either
    assert math.isnan(plane_parallax(pts, flow, K, R21, np.zeros(3)).rho)
    assert math.isnan(plane_parallax(pts[:10], flow[:10], K, R21, t21).rho)
    Ks = scale_K(K, (320, 240), (640, 480))
    assert Ks[0, 0] == pytest.approx(444.0) and Ks[1, 2] == pytest.approx(256.0)


def test_surface_offset_smoother_follows_relief_and_axis():
    """z = y - s: axial travel moves z exactly; panning over a step moves it via parallax."""
    from offline.events.kinematic_depth import surface_offset_smoother

    n = 300
    t = np.arange(n) / 15.0
    Ax = np.tile([0.0, 0.0, -1.0], (n, 1))                   # looking down
    P = np.zeros((n, 3))
    P[:, 2] = 0.15 - np.interp(t, [0, 4, 6, 20], [0, 0, 0.02, 0.02])   # advance 20 mm at 4-6 s
    P[:, 0] = np.interp(t, [0, 10, 14, 20], [0, 0, 0.03, 0.03])        # pan 30 mm at 10-14 s
    height = np.where(P[:, 0] > 0.015, 0.06, 0.08)                      # the tissue steps down 20 mm
    z_true = P[:, 2] - height                                           # 70 mm at the start
    rng = np.random.default_rng(3)
    rho = np.full(n, np.nan)
    moving = (np.gradient(P[:, 0]) > 0) | (np.abs(np.gradient(P[:, 2])) > 0)
    rho[moving] = 1.0 / (z_true[moving] * (1 + rng.normal(0, 0.03, moving.sum())))
    rho[moving.nonzero()[0][::7]] = 200.0                      # gross outliers (5 mm)
    z, zsd = surface_offset_smoother(P, Ax, rho, np.full(n, 0.05))
    assert np.all(np.isfinite(z)) and np.all(zsd > 0)
    assert np.median(np.abs(z - z_true)) < 0.002
    assert abs(z[:60].mean() - z_true[:60].mean()) < 0.003   # before any motion: from the later fixes
    assert abs((z[100] - z[50]) - (z_true[100] - z_true[50])) < 0.002    # the advance, exactly
    assert abs((z[250] - z[140]) - (z_true[250] - z_true[140])) < 0.004  # the step, from parallax
    # invalid joint states (NaN) are skipped: the pose holds, nothing else is lost
    from offline.events.kinematic_depth import camera_track

    q = np.zeros((50, 7))
    q[20:30, 2] = np.nan
    P_, A_ = camera_track(np.arange(50) * 0.01, np.arange(50) * 0.01, q)
    assert np.all(np.isfinite(P_)) and np.allclose(P_[25], P_[19])
    with pytest.raises(ValueError):
        camera_track(np.arange(5) * 0.01, np.arange(5) * 0.01, np.full((5, 7), np.nan))
    # nothing measured: NaN, the caller falls back
    assert np.all(np.isnan(surface_offset_smoother(P, Ax, np.full(n, np.nan), np.full(n, np.nan))[0]))


def test_smoother_steps_predicted_by_the_plane_follow_a_slope_the_noisy_depths_lag():
    """Panning over a slope: each pair's plane predicts the step of the working distance; with
    those steps the smoother follows the relief that noisy, sparse depth fixes alone lag behind."""
    from offline.events.kinematic_depth import surface_offset_smoother

    n = 150
    t = np.arange(n) / 15.0
    Ax = np.tile([0.0, 0.0, -1.0], (n, 1))
    P = np.zeros((n, 3))
    P[:, 2] = 0.15
    P[:, 0] = np.interp(t, [0, 3, 5, 10], [0, 0, 0.02, 0.02])          # 20 mm pan at 3-5 s
    height = 0.08 + np.interp(P[:, 0], [0.0, 0.02], [0.0, 0.008])       # over an 8 mm rise
    z_true = P[:, 2] - height
    rng = np.random.default_rng(5)
    rho = np.full(n, np.nan)
    fixes = np.arange(0, n, 5)
    rho[fixes] = 1.0 / (z_true[fixes] * (1 + rng.normal(0, 0.08, fixes.size)))
    dz = np.append(np.diff(z_true), np.nan) * (1 + rng.normal(0, 0.1, n))
    kw = dict(slope=0.3)
    z0, _ = surface_offset_smoother(P, Ax, rho, np.full(n, 0.08), **kw)
    z1, _ = surface_offset_smoother(P, Ax, rho, np.full(n, 0.08), dz_next=dz, dz_rel_sd=0.2, dz_slope=0.05, **kw)
    i, j = 45, 75                                              # the rise, as an event would measure it
    err0, err1 = (abs((z[j] - z[i]) - (z_true[j] - z_true[i])) for z in (z0, z1))
    assert err1 < 0.5 * err0 and err1 < 0.001, (err0, err1)
    # off (dz_rel_sd 0), the steps are not used
    np.testing.assert_array_equal(surface_offset_smoother(P, Ax, rho, np.full(n, 0.08), dz_next=dz, **kw)[0], z0)


def test_fused_depth_recovers_start_distance():
    from offline.events.kinematic_depth import fused_log_depth

    t = _t(20)
    travel = np.interp(t, [0, 4, 6, 12, 14, 20], [0, 0, 0.02, 0.02, -0.01, -0.01])   # m, forward +
    z_true = 0.08 - travel
    rng = np.random.default_rng(0)
    logz_img = np.log(z_true / 0.08) + rng.normal(0, 0.002, t.size)   # relative, noisy, like z~
    lz, z0 = fused_log_depth(t, travel, logz_img, np.ones(t.size, bool))
    assert z0 == pytest.approx(0.08, rel=0.05)
    assert np.max(np.abs(np.exp(lz) - z_true)) < 0.005
    # no axial travel: no scale, the image cue is returned
    lz, z0 = fused_log_depth(t, np.zeros(t.size), logz_img, np.ones(t.size, bool))
    assert math.isnan(z0) and np.allclose(lz, logz_img)


# ------------------------------------------------------------------ evaluation math
def test_matching_and_prf1_by_hand():
    # truth: A [0, 2], B [4, 6];  pred: [0, 2] (tIoU 1 with A), [4.5, 6.5] (0.6 with B), [8, 9] (FP)
    truth = {"events": [{"type": "depth", "t_s": 0, "t_e": 2}, {"type": "depth", "t_s": 4, "t_e": 6},
                        {"type": "interaction", "t_s": 1, "t_e": 3}]}
    pred = [("depth", 0, 2), ("depth", 4.5, 6.5), ("depth", 8, 9), ("interaction", 2.5, 5)]
    e = ev.evaluate_bag(pred, truth)
    d = e.classes["depth"]
    assert (d.tp, d.n_pred, d.n_true) == (2, 3, 2)
    assert d.precision == pytest.approx(2 / 3) and d.recall == 1.0
    assert d.f1 == pytest.approx(0.8)
    assert d.mean_tiou == pytest.approx((1.0 + 1.5 / 2.5) / 2)
    i = e.classes["interaction"]          # tIoU 0.5/4 = 0.125: not matched
    assert (i.tp, i.precision, i.recall, i.f1) == (0, 0.0, 0.0, 0.0)
    assert math.isnan(e.classes["visibility"].f1)       # nothing predicted, nothing true
    # exactly 0.5 counts; one prediction never matches two truths
    assert len(ev.match_intervals([(0, 2)], [(0, 1), (1, 2)])) == 1
    assert ev.match_intervals([(0, 1)], [(0, 2)], 0.5) == [(0, 0, 0.5)]
    s = ev.summarize([e, e])
    assert s["classes"]["depth"]["tp"] == 4 and s["classes"]["depth"]["f1"] == pytest.approx(0.8)
    # time offset between the parser's clock and the truth's
    e2 = ev.evaluate_bag([("depth", -1, 1)], {"events": truth["events"][:1]}, t_offset=1.0)
    assert e2.classes["depth"].tp == 1


@pytest.mark.timeout(30)
def test_depth_mae_median_ratio():
    t = np.linspace(0, 10, 301)
    z_true = 0.08 + 0.02 * np.sin(t / 2)
    z_rel = z_true / 0.08 * 1.0                     # exact up to scale
    d = ev.depth_errors(t, z_rel, t, z_true, [(0, 3), (3, 8)], metric=False)
    assert d.scale == pytest.approx(np.median(z_true) / np.median(z_rel))
    assert d.mae_mm_scaled == pytest.approx(0.0, abs=1e-9) and max(d.change_abs_err_mm_scaled) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(d.mae_mm) and d.change_abs_err_mm == []          # relative: no metric figure
    # a 10 % error on the relative changes: |k 1.1 dz_rel - dz_true| = |dz_true| |1.1 k / 0.08 - 1|
    z_bad = 1.0 + 1.1 * (z_rel - 1.0)
    d = ev.depth_errors(t, z_bad, t, z_true, [(0, 3)], metric=False)
    true_change_mm = (np.interp(3, t, z_true) - z_true[0]) * 1000
    assert d.change_abs_err_mm_scaled[0] == pytest.approx(abs(true_change_mm) * abs(1.1 * d.scale / 0.08 - 1.0))
    assert d.change_abs_err_mm_scaled[0] > 0


@pytest.mark.timeout(30)
def test_depth_errors_metric_without_scaling():
    t = np.linspace(0, 10, 301)
    z_true = 0.08 + 0.02 * np.sin(t / 2)
    ivs = [(0, 3), (3, 8)]
    dz_true = [np.interp(b, t, z_true) - np.interp(a, t, z_true) for a, b in ivs]
    # 3 mm too far everywhere: frame error 3 mm, the changes exact; no scale applied
    d = ev.depth_errors(t, z_true + 0.003, t, z_true, ivs)
    assert d.metric and d.mae_mm == pytest.approx(3.0)
    assert d.change_abs_err_mm == pytest.approx([0.0, 0.0], abs=1e-9)
    k = np.median(z_true) / np.median(z_true + 0.003)                 # the scaled figure does fit a scale
    assert d.scale == pytest.approx(k)
    assert d.change_abs_err_mm_scaled == pytest.approx([abs((k - 1) * x) * 1000 for x in dz_true])
    # 10 % too far: metric change errors 0.1 |dz_true|; the median ratio (1 / 1.1) hides it entirely
    d = ev.depth_errors(t, 1.1 * z_true, t, z_true, ivs)
    assert d.change_abs_err_mm == pytest.approx([0.1 * abs(x) * 1000 for x in dz_true])
    assert d.mae_mm == pytest.approx(0.1 * np.mean(z_true) * 1000)
    assert d.scale == pytest.approx(1 / 1.1) and d.mae_mm_scaled == pytest.approx(0.0, abs=1e-9)
    assert max(d.change_abs_err_mm_scaled) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.timeout(30)
def test_evaluate_bag_metric_and_relative_depth_sources():
    t = np.linspace(0, 10, 301)
    z_true = 0.08 + 0.02 * np.sin(t / 2)
    truth = {"events": [{"type": "depth", "t_s": 0.0, "t_e": 3.0, "subtype": "retreat"}],
             "depth": {"t": t.tolist(), "z": z_true.tolist()}}
    dz_true_mm = (np.interp(3, t, z_true) - z_true[0]) * 1000
    met = ev.evaluate_bag([], truth, "metric_bag", z_t=t, z=1.1 * z_true, z_source="parallax")
    assert met.depth_metric and met.depth_source == "parallax"
    assert met.depth_change_abs_err_mm == pytest.approx([0.1 * abs(dz_true_mm)])
    assert met.depth_change_abs_err_mm_scaled == pytest.approx([0.0], abs=1e-9)
    rel = ev.evaluate_bag([], truth, "relative_bag", z_t=t, z=z_true / 0.08 * 1.1, z_source="image")
    assert not rel.depth_metric and math.isnan(rel.depth_mae_mm) and rel.depth_change_abs_err_mm == []
    assert np.isfinite(rel.depth_mae_mm_scaled) and len(rel.depth_change_abs_err_mm_scaled) == 1
    # the default source is relative: a depth of unstated source is never taken as metric
    assert not ev.evaluate_bag([], truth, z_t=t, z=z_true).depth_metric
    s = ev.summarize([met, rel])
    assert s["depth_bags"] == 2 and s["depth_bags_metric"] == 1 and s["depth_bags_relative"] == ["relative_bag"]
    assert s["depth_sources"] == {"image": 1, "parallax": 1}
    assert s["depth_change_n"] == 1 and s["depth_change_mae_mm"] == pytest.approx(0.1 * abs(dz_true_mm))
    assert s["depth_mae_mm"] == pytest.approx(met.depth_mae_mm)          # the relative bag left out
    assert s["depth_change_n_scaled"] == 2 and np.isfinite(s["depth_mae_mm_scaled"])
    assert s["depth_scale_metric"]["median"] == pytest.approx(1 / 1.1)
    table = ev.format_table(s)
    assert "metric, no scale fitted; 1 of 2 bags" in table and "relative_bag" in table
    assert "scaled to the truth per bag (median ratio" in table
    assert table.index("metric, no scale fitted") < table.index("scaled to the truth per bag")
    s = ev.summarize([rel])
    assert math.isnan(s["depth_change_mae_mm"]) and math.isnan(s["depth_mae_mm"]) and s["depth_change_n"] == 0
    assert np.isfinite(s["depth_change_mae_mm_scaled"]) and "no bag has a metric depth" in ev.format_table(s)


# ------------------------------------------------------------------ representation
def test_masks_and_hierarchical_normalisation():
    rng = np.random.default_rng(0)
    m = type_mask("depth")
    assert m[STATE_DIM:].all()                                        # action always applies
    assert not m[FEATURE_NAMES.index("sdef_mean")] and m[FEATURE_NAMES.index("depth_dir")]

    def video(offset: float, scale: float, n: int = 6) -> list[Event]:
        out = []
        for k in range(n):
            typ = ("interaction", "depth", "visibility", "contamination")[k % 4]
            mk = type_mask(typ)
            x = np.where(mk, rng.normal(size=len(FEATURE_NAMES)), 0.0)
            out.append(Event(typ, "", k, k + 1, x, mk))
        return out

    a = video(0, 1)
    b = [Event(e.type, "", e.t_s, e.t_e, np.where(e.mask, 5.0 + 3.0 * e.x, 0.0), e.mask) for e in a]
    na, nb = normalize([a, b])
    # within-video z-score: a video that is an affine copy of another normalises identically
    assert np.allclose(na, nb)
    for row, e in zip(na, a):
        assert np.all(row[~e.mask] == 0)
        assert np.linalg.norm(row) == pytest.approx(1.0) or np.linalg.norm(row) == 0.0
    assert normalize([]) == []


def test_params_round_trip():
    p = EventParams().replace(depth={"tau_z": 0.2}, visibility={"enter": 0.6})
    q = EventParams.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q == p and q.depth.tau_z == 0.2
    with pytest.raises(KeyError):
        p.replace(depth={"nope": 1})
    # config/events.json is the documented default parameter set: it must stay the defaults
    cfg = Path(__file__).resolve().parents[1] / "config" / "events.json"
    assert EventParams.from_dict(json.loads(cfg.read_text())) == EventParams(), (
        "config/events.json differs from EventParams(): regenerate it (docs/events.md)")


# ------------------------------------------------------------------ bags end to end
def _spec():
    from offline.events.synthetic import SynthEvent, SynthSpec

    return SynthSpec(duration=7.0, fps=20.0, size=(320, 240), seed=3, events=[
        SynthEvent("interaction", 0.8, 2.6),
        SynthEvent("depth", 3.0, 4.2, amount=-0.3, subtype="advance"),
        SynthEvent("contamination", 4.6, 6.8, subtype="blob"),
        SynthEvent("pan", 4.4, 7.0, amount=40.0),     # persistence counts only while the view moves
    ])


@pytest.fixture(scope="module")
def tiny_bag(tmp_path_factory):
    from offline.events.synthetic import write_bag

    return write_bag(tmp_path_factory.mktemp("events") / "proc_000", _spec(), chunk_size=256 * 1024)


@pytest.mark.timeout(120)
def test_tiny_bag_end_to_end(tiny_bag, tmp_path, capsys):
    from offline.events.__main__ import main
    from offline.events.parse import load_events
    from offline.events.signals import Signals

    out = tmp_path / "e.json"
    # the tiny bag has a lens blob but no cleaning withdrawal: accept S_cont evidence alone
    pj = tmp_path / "params.json"
    pj.write_text(json.dumps({"contamination": {"require_withdrawal": False}}))
    assert main(["parse", str(tiny_bag), "--out", str(out), "--signals", str(tmp_path / "s.npz"),
                 "--params", str(pj)]) == 0
    events, doc = load_events(out)
    assert doc["info"]["frames"] == 140 and doc["info"]["t0"] == pytest.approx(100.0)
    sig = Signals.load(tmp_path / "s.npz")
    assert sig.n == 140 and sig.joint_q.shape == (140, 7)
    truth = json.loads((tiny_bag / "truth.json").read_text())
    e = ev.evaluate_bag(events, truth, z_t=sig.t, z=sig.z)              # the image cue: relative
    for c in ("interaction", "depth", "contamination"):
        assert e.classes[c].tp == 1, (c, [(x.type, x.t_s, x.t_e) for x in events])
    assert e.classes["visibility"].n_pred == 0
    assert [x.subtype for x in events if x.type == "depth"] == ["advance"]
    dep = [x for x in events if x.type == "depth"][0]
    assert dep.attrs()["delta_z"] < -0.15                            # zoomed in by 30 %
    assert np.mean(e.depth_change_abs_err_mm_scaled) < 3.0            # 24 mm true change
    assert e.depth_change_abs_err_mm == [] and math.isnan(e.depth_mae_mm)
    for x in events:
        assert len(x.x) == len(FEATURE_NAMES) and np.all(x.x[~x.mask] == 0)
    # the instruments with identities (the synthetic tool's shaft enters from the lower left)
    assert sig.has_instruments and sig.inst_sdef.shape == (140, 2)
    inter = [x for x in events if x.type == "interaction"]
    assert [x.instrument for x in inter] == ["left"]
    assert not sig.inst_visible[:, 1].any() and sig.inst_visible[:, 0].mean() > 0.5
    assert json.loads(out.read_text())["events"][[x.type for x in events].index("interaction")]["instrument"] == "left"
    params = EventParams.from_dict({"contamination": {"require_withdrawal": False}})
    # the rules (the fallback) find the same interaction, on the tracked tool and per instrument
    rules = params.replace(interaction={"detector": "rules"})
    by_rules = [x for x in detect_events(sig, rules) if x.type == "interaction"]
    assert [x.instrument for x in by_rules] == ["left"]
    assert tiou((by_rules[0].t_s, by_rules[0].t_e), (inter[0].t_s, inter[0].t_e)) > 0.8
    per = [x for x in detect_events(sig, rules.replace(interaction={"per_instrument": True}))
           if x.type == "interaction"]
    assert [x.instrument for x in per] == ["left"] and tiou((per[0].t_s, per[0].t_e), (inter[0].t_s, inter[0].t_e)) > 0.8
    # signals written before the instruments existed: the rules on the tracked tool alone, no identity
    with np.load(tmp_path / "s.npz") as z:
        old = {k: z[k] for k in z.files if not k.startswith("inst_")}
    np.savez(tmp_path / "old.npz", **old)
    old_sig = Signals.load(tmp_path / "old.npz")
    assert not old_sig.has_instruments
    again = [x for x in detect_events(old_sig, params.replace(interaction={"per_instrument": True}))
             if x.type == "interaction"]
    assert [x.instrument for x in again] == [""]
    assert (again[0].t_s, again[0].t_e) == pytest.approx((by_rules[0].t_s, by_rules[0].t_e), abs=1e-3)
    assert [x.instrument for x in detect_events(old_sig, params) if x.type == "interaction"] == [""]


@pytest.mark.timeout(150)
def test_parse_dir_dask_and_evaluate_cli(tiny_bag, tmp_path, capsys):
    from offline.events.__main__ import main

    d = tmp_path / "procs"
    d.mkdir()
    shutil.copytree(tiny_bag, d / tiny_bag.name)
    pj = tmp_path / "params.json"
    pj.write_text(json.dumps({"contamination": {"require_withdrawal": False}}))
    assert main(["parse-dir", str(d), "--workers", "1", "--no-progress", "--params", str(pj),
                 "--json", str(tmp_path / "run.json")]) == 0
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["ok"] == 1 and run["video_s_per_wall_s_per_core"] > 0
    assert run["cpu_s"] > 0 and run["results"][0]["cpu_s"] > 0     # the workers' parse CPU seconds
    assert (d / "events" / f"{tiny_bag.name}.events.json").is_file()
    capsys.readouterr()
    assert main(["evaluate", str(d), "--no-parse", "--json", str(tmp_path / "ev.json")]) == 0
    table = capsys.readouterr().out
    assert "interaction" in table and "change MAE" in table and "scaled to the truth per bag" in table
    s = json.loads((tmp_path / "ev.json").read_text())
    assert s["classes"]["contamination"]["f1"] == 1.0
    # redetect: the events again from the saved signals, here by the rules; the file's info is kept
    jp = d / "events" / f"{tiny_bag.name}.events.json"
    before = json.loads(jp.read_text())
    pr = tmp_path / "rules.json"
    pr.write_text(json.dumps({"contamination": {"require_withdrawal": False}, "interaction": {"detector": "rules"}}))
    assert main(["redetect", str(d), "--params", str(pr)]) == 0
    after = json.loads(jp.read_text())
    assert after["info"] == {**before["info"], "redetected": True} and after["params"]["interaction"]["detector"] == "rules"
    assert [e["type"] for e in after["events"]] == [e["type"] for e in before["events"]]
    assert main(["redetect", str(tmp_path / "nowhere")]) == 2
    # tune: the rules' thresholds; with the learned detector its section is skipped, and says why
    assert main(["tune", str(d), "--params", str(pj), "--out", str(tmp_path / "tuned.json")]) == 0
    rep = json.loads((tmp_path / "tuned.json").read_text())["report"]
    assert "train-detector" in rep["interaction"]["skipped"] and "f1" in rep["depth"]


@pytest.mark.timeout(150)
def test_eval_events_script_writes_figures_and_results(tiny_bag, tmp_path, capsys):
    """scripts/eval_events.py on one parsed tiny bag (as both sets): figures.json (strict JSON,
    other keys kept, --drop honoured) and results.md with the command in its header."""
    import importlib.util

    from offline.events.__main__ import main as events_main

    d = tmp_path / "procs"
    (d / "events").mkdir(parents=True)
    shutil.copytree(tiny_bag, d / tiny_bag.name)
    pj = tmp_path / "params.json"
    pj.write_text(json.dumps({"contamination": {"require_withdrawal": False}}))
    assert events_main(["parse", str(d / tiny_bag.name), "--out", str(d / "events" / f"{tiny_bag.name}.events.json"),
                        "--signals", str(d / "events" / f"{tiny_bag.name}.signals.npz"), "--params", str(pj)]) == 0
    path = Path(__file__).resolve().parents[1] / "scripts" / "eval_events.py"
    spec = importlib.util.spec_from_file_location("eval_events", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "out"
    out.mkdir()
    (out / "figures.json").write_text(json.dumps({"throughput": {"1_worker": 1.78}, "stale": 1}))
    bench = tmp_path / "events.txt"
    assert mod.main(["--tune", str(d), "--heldout", str(d), "--untuned", str(d), "--params", str(pj),
                     "--out", str(out), "--drop", "stale", "--variant", 'image depth={"depth": {"source": "image"}}',
                     "--bench", str(bench)]) == 0
    btxt = bench.read_text()
    assert "held-out (never tuned on): 1 procedures" in btxt and "more procedures never tuned on: 1" in btxt
    assert "held-out and these pooled (2 procedures never tuned on): interaction F1" in btxt

    def no_nan(x):
        raise AssertionError(f"non-JSON constant {x}")

    fig = json.loads((out / "figures.json").read_text(), parse_constant=no_nan)
    assert fig["throughput"] == {"1_worker": 1.78} and "stale" not in fig       # merged, not clobbered
    assert fig["eval_events"]["kept_keys"] == ["throughput"]
    h = fig["heldout"]
    assert h["bags"] == 1 and h["bag_names"] == [tiny_bag.name] and h["seeds"] == [3]
    assert h["classes"]["contamination"]["f1"] == 1.0 and fig["heldout_per_bag_f1"][tiny_bag.name]["depth"] == 1.0
    pool = fig["never_tuned_pooled"]                 # the same bag twice: twice the counts, the same F1
    assert pool["bags"] == 2 and fig["untuned_per_bag_f1"] == fig["heldout_per_bag_f1"]
    for c, v in pool["classes"].items():
        assert (v["tp"], v["n_true"]) == (2 * h["classes"][c]["tp"], 2 * h["classes"][c]["n_true"])
        assert v["f1"] == h["classes"][c]["f1"] or (v["f1"] is None and h["classes"][c]["f1"] is None)
    for k in ("depth_change_mae_mm", "depth_mae_mm", "depth_change_mae_mm_scaled", "depth_mae_mm_scaled",
              "depth_bags", "depth_bags_metric", "depth_bags_relative", "depth_sources"):
        assert k in h, k
    assert h["depth_bags"] == 1 and np.isfinite(h["depth_change_mae_mm_scaled"])
    if h["depth_bags_metric"]:
        assert np.isfinite(h["depth_change_mae_mm"])
    else:                                   # a relative depth: no metric figure, and it says why
        assert h["depth_change_mae_mm"] is None and h["depth_bags_relative"] == [tiny_bag.name]
    v = fig["heldout_variants"]["image depth"]
    assert v["depth_bags_relative"] == [tiny_bag.name] and v["depth_change_mae_mm"] is None
    assert v["depth_change_mae_mm_scaled"] is not None
    # the learned interaction detector: named with its training seeds in both outputs
    assert fig["interaction_detector"]["model"] == "offline/events/models/interaction_tcn.pt"
    assert "Interaction events: the learned detector" in (out / "results.md").read_text()
    assert "detector: interaction events by the learned detector" in btxt
    meta = fig["eval_events"]
    assert meta["command"].startswith("python scripts/eval_events.py --tune") and meta["code_version"] and meta["date"]
    md = (out / "results.md").read_text()
    assert "scripts/eval_events.py --tune" in md and meta["code_version"] in md and "| contamination |" in md
    assert "scaled to the truth per bag" in md and "| image depth |" in md
    assert "### Every procedure never tuned on, pooled: 2 procedures" in md
    # a bag without results is an error, and nothing is written
    shutil.copytree(tiny_bag, d / "proc_001")
    (out / "results.md").unlink()
    assert mod.main(["--tune", str(d), "--heldout", str(d), "--out", str(out)]) == 2
    assert "proc_001" in capsys.readouterr().err and not (out / "results.md").exists()
    # a procedure the detector was trained on (the bundled one saw proc_0003, seed 3) is refused
    # as held-out; a detector trained here (train-detector) and retrained (--retrain) is reported
    seen = tmp_path / "seen"
    shutil.copytree(d, seen)
    (seen / tiny_bag.name).rename(seen / "proc_0003")
    assert mod.main(["--tune", str(d), "--heldout", str(seen), "--params", str(pj), "--out", str(tmp_path / "out2")]) == 2
    assert "was trained on proc_0003" in capsys.readouterr().err
    model = tmp_path / "det.pt"
    assert events_main(["train-detector", str(d), "--seeds", "3", "--steps", "3", "--models", "1",
                        "--out", str(model)]) == 0
    assert json.loads(model.with_suffix(".json").read_text())["procedures"] == [tiny_bag.name]
    other = tmp_path / "other"                        # the same bag under a name the detector never saw
    shutil.copytree(tiny_bag, other / "proc_777")
    (other / "events").mkdir()
    for suffix in (".events.json", ".signals.npz"):
        shutil.copy(d / "events" / f"{tiny_bag.name}{suffix}", other / "events" / f"proc_777{suffix}")
    pj2 = tmp_path / "params2.json"
    pj2.write_text(json.dumps({"contamination": {"require_withdrawal": False},
                               "interaction": {"model_path": str(model)}}))
    assert mod.main(["--tune", str(other), "--heldout", str(other), "--params", str(pj2), "--out", str(tmp_path / "out2"),
                     "--retrain", "1"]) == 0
    fig = json.loads((tmp_path / "out2" / "figures.json").read_text())
    assert [r["random_state"] for r in fig["detector_retrained"]] == [100]
    assert fig["detector_retrained"][0]["heldout"]["n_true"] == 1
    # --cv: the decoding grid cross-validated over the training procedures (here two copies)
    shutil.copytree(tiny_bag, other / "proc_778")
    for suffix in (".events.json", ".signals.npz"):
        shutil.copy(d / "events" / f"{tiny_bag.name}{suffix}", other / "events" / f"proc_778{suffix}")
    cv = tmp_path / "cv.md"
    assert events_main(["train-detector", str(other), "--cv", "2", "--steps", "3", "--models", "1",
                        "--cv-out", str(cv)]) == 0
    rows = [ln for ln in cv.read_text().splitlines() if ln.startswith("| 0.")]
    assert len(rows) == 24 and all(ln.endswith("/ 2 |") for ln in rows)       # 2 true interactions in all
    assert events_main(["train-detector", str(other), "--cv", "3"]) == 2       # more folds than procedures


@pytest.mark.timeout(60)
def test_truncated_bag_clear_error(tiny_bag, tmp_path, capsys):
    from offline.events.__main__ import main
    from offline.events.parse import EventParseError, parse_bag

    cut = tmp_path / "cut"
    cut.mkdir()
    src = next(tiny_bag.glob("*.mcap"))
    data = src.read_bytes()
    (cut / "cut_0.mcap").write_bytes(data[: int(len(data) * 0.4)])
    with pytest.raises(EventParseError, match="truncated"):
        parse_bag(cut)
    assert main(["parse", str(cut), "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "truncated" in err and "--allow-truncated" in err
    res = parse_bag(cut, allow_truncated=True)
    assert 2 <= res.info["frames"] < 140 and res.info["truncated"]
    with pytest.raises(EventParseError, match="no such bag|cannot open"):
        parse_bag(tmp_path / "missing")


# ------------------------------------------------------------------ real data
def test_smoke_pairs_ranked_by_visibility_score(realdata):
    worse = 0
    for n in range(1, 26):
        sm = cv2.imread(str(realdata / "smoke_pairs" / "smoky" / f"{n}.jpg"))[:, :, ::-1]
        cl = cv2.imread(str(realdata / "smoke_pairs" / "clear" / f"{n}.jpg"))[:, :, ::-1]
        worse += visibility_score(np.ascontiguousarray(sm)) < visibility_score(np.ascontiguousarray(cl))
    assert worse == 25


@pytest.mark.timeout(90)
def test_real_video_smoky_stretch_gives_visibility_event(realdata):
    from offline.events.parse import parse_video

    start = 190                                   # frames 190-309: a smoke puff over frames ~237-258
    res = parse_video(realdata / "cholec_smoke_1000f_256px.mp4", start_frame=start, max_frames=120)
    fps = res.info["fps"]
    assert fps == pytest.approx(33.33, abs=0.1)
    cuts = [start + int(i) - 1 for i in np.flatnonzero(res.signals.cut)]
    assert cuts == [194, 227, 302]                # the README's hard cuts in this stretch
    vis = [(start + e.t_s * fps, start + e.t_e * fps) for e in res.events if e.type == "visibility"]
    assert any(a <= 250 and b >= 245 for a, b in vis), vis
    assert not any(e.type == "contamination" for e in res.events)
