"""Tests of the classical tool-tip tracker (lapcam_nodes/core/tool_tracker.py).

Real footage: floors below what scripts/eval_tracker.py measured (docs/tracker/README.md)
with a margin for decoder/platform differences. Synthetic images: a pink fBm tissue
texture with a drawn instrument polygon whose tip is known exactly.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from offline.video import in_bars, read_rgb_frames

from lapcam_nodes.core.tool_tracker import (
    TipDetection, ToolTipTracker, TrackerParams, detect_candidates, detect_tip)
from lapcam_nodes.core.images import as_rgb8

LABELS = Path(__file__).resolve().parents[1] / "docs" / "tracker" / "real_labels_every10.csv"


# ----------------------------------------------------------------------------- synthetic scenes
def tissue(h: int, w: int, seed: int = 0, haze: float = 0.0) -> np.ndarray:
    """Pink/red tissue: fBm ("pink") noise in brightness and redness, uint8 RGB."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((h, w), np.float32)
    amp_sum = 0.0
    for octave in range(5):
        cells = 4 * 2 ** octave
        small = rng.standard_normal((cells, cells)).astype(np.float32)
        acc += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) / 2 ** octave
        amp_sum += 1.0 / 2 ** octave
    n = acc / amp_sum
    n2 = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 3)
    base = np.array([205.0, 115.0, 105.0], np.float32)
    img = base[None, None, :] * (1.0 + 0.18 * n[..., None])
    img[..., 1:] += 25.0 * n2[..., None]              # pale vs red patches
    img = np.clip(img, 0, 255)
    if haze > 0:                                      # surgical smoke: whitish-blue veil
        img = (1 - haze) * img + haze * np.array([225.0, 222.0, 230.0])
    return np.clip(img, 0, 255).astype(np.uint8)


def draw_instrument(img: np.ndarray, entry: tuple[float, float], tip: tuple[float, float],
                    width: float, shaft_rgb=(85, 85, 92), jaw_rgb=(165, 167, 172),
                    jaw_len: float = 0.0, pointed: bool = False, taper: float = 0.5) -> np.ndarray:
    """A straight instrument from ``entry`` (outside/at the border) to ``tip``.

    With ``jaw_len`` the distal part is drawn in ``jaw_rgb`` (metallic jaw); with
    ``pointed`` the end tapers to the tip point over ``taper`` x width (a closed
    grasper's nose). The tip is the distal end point on the centre line.
    """
    out = img.copy()
    e, t = np.array(entry, float), np.array(tip, float)
    a = (t - e) / np.linalg.norm(t - e)
    nrm = np.array([-a[1], a[0]])
    hw = width / 2.0

    def quad(p0, p1, w0, w1):
        return np.array([p0 + nrm * w0, p1 + nrm * w1, p1 - nrm * w1, p0 - nrm * w0])

    sh = 16  # fixed-point subpixel drawing
    tl = taper * width if pointed else 0.0
    end = t - a * (jaw_len + tl)
    polys = [(quad(e, end, hw, hw), shaft_rgb)]
    if jaw_len > 0:
        jend = t - a * tl
        polys.append((quad(end, jend, hw * 0.7, hw * 0.7), jaw_rgb))
        end, hw_end, col = jend, hw * 0.7, jaw_rgb
    else:
        hw_end, col = hw, shaft_rgb
    if pointed:
        polys.append((np.array([end + nrm * hw_end, t, end - nrm * hw_end]), col))
    for poly, colour in polys:
        cv2.fillPoly(out, [np.round(poly * sh).astype(np.int32)], colour, cv2.LINE_AA, shift=4)
    return out


SCENES = [
    # (h, w, entry, tip, width, kwargs)
    (256, 256, (260, 60), (120, 130), 24, {}),                                  # from the right
    (256, 256, (-5, 200), (130, 110), 20, {"pointed": True}),                   # from the left, pointed
    (256, 256, (120, 262), (140, 120), 22, {"jaw_len": 18}),                    # from the bottom, jaw
    (480, 640, (660, 500), (380, 260), 48, {"jaw_len": 30}),                    # corner, 640x480
    (480, 640, (300, -10), (340, 250), 40, {"shaft_rgb": (14, 14, 16), "jaw_len": 28}),  # black shaft, top
    (480, 640, (-20, 380), (300, 300), 44, {"shaft_rgb": (18, 18, 20), "jaw_rgb": (170, 171, 178),
                                            "jaw_len": 30}),                   # sim-like
    (256, 256, (200, 262), (90, 90), 18, {"jaw_len": 14, "pointed": True}),    # jaw with a nose
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("k", range(len(SCENES)))
def test_synthetic_tip_error_below_5px(k):
    h, w, entry, tip, width, kw = SCENES[k]
    img = draw_instrument(tissue(h, w, seed=k), entry, tip, width, **kw)
    d = detect_tip(img)
    assert d.visible, f"scene {k}: not detected"
    err = math.hypot(d.u - tip[0], d.v - tip[1])
    assert err < 5.0, f"scene {k}: tip error {err:.1f} px at ({d.u:.1f}, {d.v:.1f}), truth {tip}"
    assert 0.3 <= d.confidence <= 1.0
    # the axis points from the entry toward the tip
    a = np.subtract(tip, entry) / np.linalg.norm(np.subtract(tip, entry))
    assert float(np.dot(a, d.axis)) > 0.95


@pytest.mark.timeout(60)
def test_long_taper_tip_bias_is_bounded():
    """The tip is the centre of the distal end region (boundary points within a third
    of the shaft width of the far end), so a long sharp taper reads a little short of
    its apex: bounded by half the shaft width, and along the axis (never sideways)."""
    tip, entry, width = (300.0, 300.0), (-20.0, 380.0), 44.0
    img = draw_instrument(tissue(480, 640, seed=9), entry, tip, width, pointed=True, taper=1.0)
    d = detect_tip(img)
    assert d.visible
    a = np.subtract(tip, entry) / np.linalg.norm(np.subtract(tip, entry))
    off = np.array([d.u - tip[0], d.v - tip[1]])
    assert np.linalg.norm(off) < 0.5 * width
    assert abs(float(off @ np.array([-a[1], a[0]]))) < 3.0


@pytest.mark.timeout(60)
def test_synthetic_under_smoke_still_detected():
    img = draw_instrument(tissue(256, 256, seed=7), (260, 60), (120, 130), 24)
    hazy = np.clip(0.5 * img.astype(np.float32) + 0.5 * np.array([225, 222, 230]), 0, 255).astype(np.uint8)
    d = detect_tip(hazy)
    assert d.visible
    assert math.hypot(d.u - 120, d.v - 130) < 5.0


@pytest.mark.timeout(60)
@pytest.mark.parametrize("haze", [0.0, 0.4, 0.7])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_detection_on_tissue_only(haze, seed):
    for h, w in ((256, 256), (480, 640)):
        assert not detect_tip(tissue(h, w, seed=seed, haze=haze)).visible


@pytest.mark.timeout(60)
def test_no_detection_on_uniform_or_black_images():
    assert not detect_tip(np.zeros((240, 320, 3), np.uint8)).visible
    assert not detect_tip(np.full((240, 320, 3), 128, np.uint8)).visible
    assert not detect_tip(np.full((240, 320, 3), 255, np.uint8)).visible


@pytest.mark.timeout(60)
def test_black_field_stop_is_not_an_instrument():
    """Real scopes have black corners; they touch the border but are not tools."""
    img = tissue(256, 256, seed=3)
    yy, xx = np.mgrid[:256, :256]
    img[((xx - 128) / 140.0) ** 2 + ((yy - 128) / 175.0) ** 2 > 1.0] = 0
    assert not detect_tip(img).visible
    img2 = draw_instrument(img, (260, 60), (120, 130), 24)
    d = detect_tip(img2)
    assert d.visible and math.hypot(d.u - 120, d.v - 130) < 5.0


# ----------------------------------------------------------------------------- invalid input
@pytest.mark.timeout(60)
@pytest.mark.parametrize("bad", [
    None, [[1, 2, 3]], "image",
    np.zeros((0, 0, 3), np.uint8),
    np.zeros((64, 64), np.uint8),
    np.zeros((64, 64, 1), np.uint8),
    np.zeros((64, 64, 4), np.uint8),
    np.zeros((64, 64, 3, 1), np.uint8),
    np.zeros((8, 8, 3), np.uint8),
    np.zeros((64, 64, 3), np.int16),
    np.zeros((64, 64, 3), np.uint16),
    np.zeros((64, 64, 3), bool),
    np.full((64, 64, 3), np.nan, np.float32),
    np.full((64, 64, 3), np.inf, np.float64),
    np.full((64, 64, 3), 200.0, np.float32),   # float must be in [0, 1]
    np.full((64, 64, 3), -0.5, np.float32),
])
def test_invalid_images_raise_value_error(bad):
    with pytest.raises(ValueError):
        detect_tip(bad)
    with pytest.raises(ValueError):
        ToolTipTracker().update(bad, 0.0)


@pytest.mark.timeout(60)
def test_nan_pixel_in_float_image_raises():
    img = tissue(64, 64).astype(np.float32) / 255.0
    img[10, 10, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        detect_tip(img)


@pytest.mark.timeout(60)
def test_float_image_same_as_uint8():
    img = draw_instrument(tissue(256, 256, seed=4), (260, 60), (120, 130), 24)
    a = detect_tip(img)
    b = detect_tip(img.astype(np.float32) / 255.0)
    assert a.visible and b.visible
    assert math.hypot(a.u - b.u, a.v - b.v) < 1.0


@pytest.mark.timeout(60)
def test_non_contiguous_view_is_accepted():
    img = draw_instrument(tissue(256, 256, seed=5), (260, 60), (120, 130), 24)
    bgr_view = img[..., ::-1][..., ::-1]      # a strided view, same content
    assert detect_tip(bgr_view).visible


@pytest.mark.timeout(60)
def test_bad_timestamp_raises():
    img = tissue(64, 64)
    for t in (float("nan"), float("inf"), None, "0"):
        with pytest.raises(ValueError):
            ToolTipTracker().update(img, t)


def test_float_frames_become_uint8_rgb():
    out = as_rgb8(np.ones((20, 30, 3), np.float64) * 0.5)
    assert out.dtype == np.uint8 and out.shape == (20, 30, 3) and int(out[0, 0, 0]) == 128


# ----------------------------------------------------------------------------- temporal tracker
def _frames_with_tip(tips, seed=0, size=(256, 256)):
    h, w = size
    base = tissue(h, w, seed=seed)
    return [draw_instrument(base, (w + 4, 60), tip, 24) for tip in tips]


@pytest.mark.timeout(60)
def test_tracker_acquires_after_two_frames_and_holds_briefly():
    p = TrackerParams(acquire_count=2, hold_s=0.15)
    trk = ToolTipTracker(p)
    frames = _frames_with_tip([(120, 130)] * 3)
    empty = tissue(256, 256, seed=0)
    assert not trk.update(frames[0], 0.0).visible          # first sighting: not yet
    d = trk.update(frames[1], 0.033)
    assert d.visible and math.hypot(d.u - 120, d.v - 130) < 5
    held = trk.update(empty, 0.1)                           # dropout within hold_s
    assert held.visible and held.confidence < d.confidence
    assert not trk.update(empty, 0.3).visible               # hold expired


@pytest.mark.timeout(60)
def test_tracker_smooths_jitter_and_resets_on_time_going_back():
    rng = np.random.default_rng(1)
    tips = [(120 + rng.uniform(-3, 3), 130 + rng.uniform(-3, 3)) for _ in range(24)]
    frames = _frames_with_tip(tips)
    raw = np.array([[detect_tip(f).u, detect_tip(f).v] for f in frames])
    trk = ToolTipTracker(TrackerParams(smoothing_tau_s=0.1))
    out = []
    for i, f in enumerate(frames):
        d = trk.update(f, i / 30.0)
        if d.visible:
            out.append((d.u, d.v))
    out = np.array(out)
    assert len(out) >= len(frames) - 2
    assert np.std(np.diff(out[3:], axis=0)) < 0.7 * np.std(np.diff(raw[4:], axis=0))
    assert trk.tracking
    assert not trk.update(frames[0], 0.0).visible           # time went back: reset, re-acquire
    assert trk.update(frames[1], 0.01).visible


@pytest.mark.timeout(60)
def test_tracker_ignores_one_frame_false_positive():
    trk = ToolTipTracker(TrackerParams(acquire_count=2))
    empty = tissue(256, 256, seed=2)
    flash = _frames_with_tip([(120, 130)], seed=2)[0]
    seq = [empty, empty, flash, empty, empty]
    assert not any(trk.update(f, i / 30.0).visible for i, f in enumerate(seq))


# ----------------------------------------------------------------------------- real footage
def _read_video(path: Path) -> list[np.ndarray]:
    return read_rgb_frames(path)[0]


@pytest.fixture(scope="module")
def real_run(realdata):
    frames = _read_video(realdata / "cholec_smoke_1000f_256px.mp4")
    if len(frames) < 900:
        pytest.skip("could not decode the real video")
    t0 = time.perf_counter()
    dets = [detect_tip(f) for f in frames]
    ms = (time.perf_counter() - t0) / len(frames) * 1e3
    return frames, dets, ms


@pytest.mark.timeout(60)
def test_real_video_detection_fraction(real_run):
    """Measured 0.760 of 1000 frames (docs/tracker/README.md); floor 0.65.

    About a quarter of the frames have no instrument or one the classical cue cannot
    see (chrome tools mirroring tissue, a red-lit dark shaft), so the fraction is
    not expected near 1; the 0.11 margin absorbs decoder and threshold drift.
    """
    frames, dets, _ = real_run
    frac = np.mean([d.visible for d in dets])
    assert frac >= 0.65, f"detection fraction {frac:.3f}"
    for f, d in zip(frames, dets):
        if d.visible:
            assert 0 <= d.u <= f.shape[1] - 1 and 0 <= d.v <= f.shape[0] - 1
            assert 0.0 < d.confidence <= 1.0
        else:
            assert math.isnan(d.u) and math.isnan(d.v)


@pytest.mark.timeout(60)
def test_real_video_against_hand_labels(real_run):
    """Measured on the every-10th-frame labels: 74/81 present frames detected, 0/9
    absent frames with a detection, 60/74 detections within 20 px of a labelled tip.
    Floors: 0.80 (measured 0.91), at most 1 of 9, 0.70 (measured 0.81)."""
    _, dets, _ = real_run
    present = detected = absent = fp = hits = checked = 0
    for line in LABELS.read_text().splitlines():
        if not line or line[0] == "#" or line.startswith("frame"):
            continue
        f, pres, tips = (line.split(",") + [""])[:3]
        d = dets[int(f)]
        tips = [tuple(map(float, t.split(":"))) for t in tips.split(";") if t]
        if pres == "1":
            present += 1
            detected += d.visible
            if d.visible and tips:
                checked += 1
                hits += min(math.hypot(d.u - u, d.v - v) for u, v in tips) <= 20.0
        elif pres == "0":
            absent += 1
            fp += d.visible
    assert present > 70 and absent >= 9
    assert detected / present >= 0.80
    assert fp <= 1
    assert hits / checked >= 0.70


@pytest.mark.timeout(60)
def test_real_smoke_pairs_no_false_positives(realdata):
    """The 25 smoky/clear pairs show tissue without an instrument: measured 0 and 0."""
    n_det = 0
    for k in range(1, 26):
        for kind in ("clear", "smoky"):
            bgr = cv2.imread(str(realdata / "smoke_pairs" / kind / f"{k}.jpg"))
            if bgr is None:
                pytest.skip("smoke pairs missing")
            n_det += detect_tip(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).visible
    assert n_det <= 1


@pytest.mark.timeout(60)
def test_real_video_speed_sanity(real_run):
    """Measured 1.7 ms CPU (median) per 256x256 frame; only a gross regression
    should fail here (the machine is shared, this is wall time), so the bound is loose."""
    _, _, ms = real_run
    assert ms < 25.0, f"{ms:.1f} ms per frame"


@pytest.mark.timeout(60)
def test_candidates_are_sorted_and_bounded(real_run):
    frames, _, _ = real_run
    for f in frames[::50]:
        c = detect_candidates(f)
        assert len(c) <= TrackerParams().max_candidates
        assert all(c[i].confidence >= c[i + 1].confidence for i in range(len(c) - 1))
        assert all(isinstance(x, TipDetection) for x in c)


# ----------------------------------------------------------------------------- field of view
@pytest.mark.timeout(240)
@pytest.mark.parametrize("aspect, height", [(16 / 9, 480), (4 / 3, 480), (16 / 9, 1080), (1.0, 400)])
def test_the_picture_inside_black_bars_is_the_field_of_view(real_run, aspect, height):
    """Letterboxed / pillarboxed real footage gives the tips of the bare picture: the bars are
    outside the field of view, so instruments enter the picture from its edge, not the frame's."""
    frames, plain, _ = real_run
    found = agree = 0
    errors = []
    for i in range(0, len(frames), 20):
        boxed, s, x, y = in_bars(frames[i], aspect, height)
        det = detect_tip(boxed)
        found += det.visible
        agree += det.visible == plain[i].visible
        if det.visible and plain[i].visible:
            errors.append(math.hypot((det.u - x) / s - plain[i].u, (det.v - y) / s - plain[i].v))
    n = len(range(0, len(frames), 20))
    assert agree >= 0.9 * n, (agree, n)
    assert found >= 0.6 * n
    assert np.percentile(errors, 90) < 4.0, errors       # px of the 256 px picture


def test_bars_and_a_round_stop_together():
    """A round field stop inside a pillarboxed frame: both are outside, the tool still enters."""
    img = tissue(240, 240)
    yy, xx = np.mgrid[:240, :240]
    img[(yy - 120) ** 2 + (xx - 120) ** 2 > 118 ** 2] = 0
    cv2.line(img, (0, 200), (110, 120), (150, 150, 155), 12)      # a shaft from the lower left rim
    framed = np.zeros((240, 427, 3), np.uint8)
    framed[:, 93:333] = img
    plain, boxed = detect_tip(img), detect_tip(framed)
    assert plain.visible and boxed.visible
    assert math.hypot(boxed.u - 93 - plain.u, boxed.v - plain.v) < 3.0
