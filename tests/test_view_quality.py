"""View-quality signals on real footage (smoke pairs, cholecystectomy video) and
synthetic fog / lens contamination."""
from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from offline.video import read_rgb_frames

from lapcam_nodes.core import view_quality as vq
from lapcam_nodes.core.view_quality import (
    CLEAR, CONTAMINATED, MILD, SEVERE, ViewQualityMonitor, ViewQualityParams,
)

FPS = 1000.0 / 30.0  # the real video: 33.3 fps
# continuous stretches of the real video (between the hard cuts listed in its README)
SEGMENTS = [(303, 403), (600, 700), (791, 891)]


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def video(realdata: Path) -> np.ndarray:
    frames, _ = read_rgb_frames(realdata / "cholec_smoke_1000f_256px.mp4")
    assert len(frames) == 1000
    return np.stack(frames)


def _fog(img: np.ndarray, alpha: float, haze: float = 200.0) -> np.ndarray:
    """Blend toward a uniform grey haze (alpha 0 = clear, 1 = only haze)."""
    return np.clip((1 - alpha) * img.astype(np.float32) + alpha * haze, 0, 255).astype(np.uint8)


class Blob:
    """A fixed, opaque, reddish blob (blood splatter on the lens), ~20 % of the image.

    Out of focus, so smooth: a slow 10 % shading plus fresh sensor noise (sigma 1.5)
    every frame, and a soft 6 px edge.
    """

    def __init__(self, h: int = 256, w: int = 256, area: float = 0.20, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        shade = cv2.GaussianBlur(self.rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 20)
        shade /= shade.std()
        yy, xx = np.mgrid[:h, :w]
        r = np.sqrt(area * h * w / np.pi)
        d = np.hypot(xx - 0.62 * w, yy - 0.40 * h)
        self.alpha = np.clip((r - d) / 6 + 0.5, 0, 1)[..., None]
        self.colour = np.array([140, 35, 40], np.float32)[None, None, :] * (1 + 0.1 * shade[..., None])

    def __call__(self, img: np.ndarray) -> np.ndarray:
        col = self.colour + self.rng.normal(0, 1.5, img.shape)
        return np.clip(img * (1 - self.alpha) + col * self.alpha, 0, 255).astype(np.uint8)


# ---------------------------------------------------------------- stateless signals

def test_smoke_pairs_visibility_ranks_smoky_below_clear(realdata: Path) -> None:
    p = ViewQualityParams(channel_order="bgr")
    below = {"visibility": 0, "focus": 0, "contrast": 0}
    for n in range(1, 26):
        s = vq.analyse(cv2.imread(str(realdata / "smoke_pairs" / "smoky" / f"{n}.jpg")), p)
        c = vq.analyse(cv2.imread(str(realdata / "smoke_pairs" / "clear" / f"{n}.jpg")), p)
        below["focus"] += s.focus < c.focus
        below["contrast"] += s.contrast < c.contrast
        below["visibility"] += vq.visibility(s.focus, s.contrast) < vq.visibility(c.focus, c.contrast)
    assert below == {"visibility": 25, "focus": 25, "contrast": 25}


def test_visibility_score_matches_analyse(realdata: Path) -> None:
    img = cv2.imread(str(realdata / "smoke_pairs" / "clear" / "1.jpg"))
    p = ViewQualityParams(channel_order="bgr")
    a = vq.analyse(img, p)
    assert vq.visibility_score(img, p) == pytest.approx(np.sqrt(a.focus * a.contrast))
    assert vq.focus(img, p) == a.focus and vq.contrast(img, p) == a.contrast
    assert vq.visibility_score(img, p, a.focus, a.contrast) == pytest.approx(1.0)


def test_signals_comparable_across_resolutions(video: np.ndarray) -> None:
    f256 = vq.analyse(video[350])
    f512 = vq.analyse(cv2.resize(video[350], (512, 512), interpolation=cv2.INTER_CUBIC))
    assert f512.focus == pytest.approx(f256.focus, rel=0.15)
    assert f512.contrast == pytest.approx(f256.contrast, rel=0.05)
    assert f512.degraded.shape == f256.degraded.shape == (64, 64)
    wide = vq.analyse(cv2.resize(video[350], (640, 480)))
    assert wide.degraded.shape == (64, 85)


def test_gain_invariance(video: np.ndarray) -> None:
    """Automatic gain control: scaling the image leaves F and C (nearly) unchanged."""
    img = video[650]
    darker = (img.astype(np.float32) * 0.7).astype(np.uint8)
    a, b = vq.analyse(img), vq.analyse(darker)
    assert b.focus == pytest.approx(a.focus, rel=0.05)
    assert b.contrast == pytest.approx(a.contrast, rel=0.05)


def test_field_stop_corners_are_outside_the_roi(video: np.ndarray) -> None:
    a = vq.analyse(video[500])
    assert not a.roi[0, 0] and not a.roi[-1, -1]
    assert a.roi[32, 32]
    assert 0.8 < a.fov_fraction < 0.99


def test_degraded_cells_find_the_blob(video: np.ndarray) -> None:
    blob = Blob()
    d = vq.degraded_cells(blob(video[500]))
    inside = cv2.resize(blob.alpha[..., 0], (64, 64), interpolation=cv2.INTER_AREA) > 0.999
    assert d[inside].mean() > 0.85  # 0.89 with colour_tex_ratio 0.25 (0.40 found more, and also shadowed tissue)
    assert d[~inside].mean() < 0.1


def test_grey_and_float_inputs(video: np.ndarray) -> None:
    grey = cv2.cvtColor(video[400], cv2.COLOR_RGB2GRAY)
    a = vq.analyse(grey)
    b = vq.analyse(video[400].astype(np.float32) / 255.0)
    c = vq.analyse(video[400])
    assert a.focus > 0 and a.contrast > 0
    assert b.focus == pytest.approx(c.focus, rel=1e-4)
    assert vq.analyse(grey[..., None]).focus == pytest.approx(a.focus)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((64, 64), np.int32), "dtype"),
    (np.zeros((64, 64), np.uint16), "dtype"),
    (np.zeros((64, 64, 4), np.uint8), "shape"),
    (np.zeros((64,), np.uint8), "shape"),
    (np.zeros((16, 64, 3), np.uint8), "too small"),
    (np.full((64, 64, 3), np.nan, np.float32), "NaN"),
    (np.full((64, 64, 3), 2.0, np.float32), r"\[0, 1\]"),
    ([[0, 1], [2, 3]], "numpy array"),
    (None, "numpy array"),
])
def test_bad_images_raise_value_error(bad, match) -> None:
    with pytest.raises(ValueError, match=match):
        vq.analyse(bad)
    m = ViewQualityMonitor()
    with pytest.raises(ValueError, match=match):
        m.update(bad, 0.0)


def test_bad_time_raises_and_keeps_state(video: np.ndarray) -> None:
    m = ViewQualityMonitor()
    m.update(video[300], 0.0)
    for t in (float("nan"), float("inf"), "soon", None):
        with pytest.raises(ValueError):
            m.update(video[301], t)
    assert m._last_t == 0.0


def test_bad_params_raise() -> None:
    with pytest.raises(ValueError):
        ViewQualityParams(mild_enter=0.3, severe_enter=0.5)
    with pytest.raises(ValueError):
        ViewQualityParams(channel_order="rgba")


# ---------------------------------------------------------------- contamination

@pytest.mark.timeout(120)
def test_blob_contamination_flagged_within_the_motion_window_and_only_with_blob(video: np.ndarray) -> None:
    """Whole real video; the blob is on for frames [150k, 150k+150) with k odd.  The view moves: the
    motion channel flags it once its K_w of motion (motion_window_s, 1.2 s) is full; with
    contamination_hold_s that starts a cleaning within the 2.5 s target."""
    blob = Blob()
    m = ViewQualityMonitor()
    rows = []
    for i, f in enumerate(video):
        on = (i // 150) % 2 == 1
        s = m.update(blob(f) if on else f, i / FPS)
        rows.append((on, s.contaminated, s.level == CONTAMINATED, s.contamination))
    rows = np.array(rows, dtype=float)
    for start in range(150, 1000, 300):
        seg = rows[start:start + 150]
        first = int(np.argmax(seg[:, 2] > 0))
        assert seg[first, 2] == 1.0, f"blob from frame {start} never flagged"
        assert first / FPS <= ViewQualityParams().motion_window_s + 1e-9, \
            f"blob from frame {start} flagged after {first / FPS:.2f} s"
        assert seg[first:, 2].all(), f"blob from frame {start}: flag dropped while the blob is on"
    for start in range(0, 1000, 300):
        seg = rows[start:start + 150]
        # the exit hysteresis (T_min) may hold the level for 0.6 s after the blob is gone
        settle = 0 if start == 0 else int(np.ceil((0.8 + 0.6) * FPS))
        assert not seg[:, 1][int(0.8 * FPS):].any(), f"S_cont >= tau without blob from frame {start}"
        assert not seg[settle:, 2].any(), f"level CONTAMINATED without blob from frame {start}"


@pytest.mark.timeout(120)
def test_no_contamination_on_the_clean_video(video: np.ndarray) -> None:
    m = ViewQualityMonitor()
    samples = [m.update(f, i / FPS) for i, f in enumerate(video)]
    s_cont = np.array([s.contamination for s in samples])
    assert s_cont.max() < ViewQualityParams().tau_cont
    assert all(s.level != CONTAMINATED for s in samples)


def test_contamination_needs_a_full_window(video: np.ndarray) -> None:
    """A blob present from the first frame is flagged only once the motion channel's K_w of
    moving frames exist (motion_window_s: the real view moves)."""
    blob = Blob()
    m = ViewQualityMonitor()
    kw = m.p.motion_window_s
    first = None
    for k, i in enumerate(range(600, 700)):
        s = m.update(blob(video[i]), k / FPS)
        if s.contaminated and first is None:
            first = s.t
    assert first is not None and kw - 0.05 <= first <= kw + 0.2


def test_moving_blob_is_not_contamination(video: np.ndarray) -> None:
    """The same smooth red 20 % disc, but moving across the image at 3 px/frame
    (100 px/s, 0.6 of its diameter per K_w; an occluder moving with the scene) is
    not lens contamination (max S_cont 0.07); held still it is."""
    for speed, expect in ((3, False), (0, True)):
        blob = Blob()
        m = ViewQualityMonitor()
        flags = []
        for k, i in enumerate(range(600, 700)):
            shift = (k * speed) % 256
            a = np.roll(blob.alpha, shift, axis=1)
            col = np.roll(blob.colour, shift, axis=1)
            img = np.clip(video[i] * (1 - a) + col * a, 0, 255).astype(np.uint8)
            flags.append(m.update(img, k / FPS).contaminated)
        assert any(flags) == expect, speed


def _panned(frame: np.ndarray, organ: bool, n: int = 120, amp: float = 14.0, seed: int = 0):
    """A scene larger than the view (a real frame scaled to 320 px), optionally with a smooth
    blood-red organ in it (about a third of the view, soft edge, slow shading, fresh noise
    each frame), seen through a 256 px view that pans back and forth (+-amp px, 1 s period at
    30 fps): the organ moves with the scene."""
    rng = np.random.default_rng(seed)
    scene = cv2.resize(frame, (320, 320), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    if organ:
        yy, xx = np.mgrid[:320, :320]
        d = np.hypot((xx - 235) / 85.0, (yy - 160) / 110.0)
        alpha = np.clip((1.0 - d) * 12 + 0.5, 0, 1)[..., None]
        shade = cv2.GaussianBlur(rng.normal(0, 1, (320, 320)).astype(np.float32), (0, 0), 25)
        colour = np.array([140, 35, 40], np.float32) * (1 + 0.1 * (shade / shade.std()))[..., None]
        scene = scene * (1 - alpha) + colour * alpha
    for k in range(n):
        dx = int(round(amp * np.sin(2 * np.pi * k / 30)))
        dy = int(round(0.5 * amp * np.cos(2 * np.pi * k / 30)))
        view = scene[32 + dy:288 + dy, 32 + dx:288 + dx] + rng.normal(0, 1.5, (256, 256, 3))
        yield k / 30.0, np.clip(view, 0, 255).astype(np.uint8)


@pytest.mark.timeout(120)
def test_smooth_organ_moving_with_the_scene_is_not_contamination(video: np.ndarray) -> None:
    """A large smooth red organ in a panning view stays smooth in its inner cells however the view
    moves, so persistence alone reads it as a splatter (lens_check off: CONTAMINATED, the clean
    procedures' false withdrawals); its edges move with the scene, so the lens test drops it.
    The same pan with a blob fixed on the lens is contaminated."""
    def run(params: ViewQualityParams, organ: bool, blob: Blob | None = None) -> tuple[float, bool]:
        m = ViewQualityMonitor(params)
        out = [m.update(blob(img) if blob else img, t) for t, img in _panned(video[650], organ)]
        return max(s.contamination for s in out), any(s.level == CONTAMINATED for s in out)

    s_off, cont_off = run(ViewQualityParams(lens_check=False), organ=True)
    assert cont_off and s_off >= ViewQualityParams().tau_cont, s_off   # the failure the check is for
    s_on, cont_on = run(ViewQualityParams(), organ=True)
    assert not cont_on and s_on < ViewQualityParams().tau_report, s_on
    s_blob, cont_blob = run(ViewQualityParams(), organ=False, blob=Blob())
    assert cont_blob and s_blob >= 0.15, s_blob


# ---------------------------------------------------------------- fog levels

def _run_phases(video, seg, phases, haze=200.0, params=None):
    m = ViewQualityMonitor(params)
    out, k = [], 0
    for name, alpha in phases:
        for i in range(*seg):
            s = m.update(_fog(video[i], alpha, haze) if alpha else video[i], k / FPS)
            out.append((name, s.level, s.visibility))
            k += 1
    return out


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seg", SEGMENTS)
def test_synthetic_fog_levels(video: np.ndarray, seg) -> None:
    """Same stretch of real video: clear, then 30 % haze, 75 % haze, clear again.
    After T_min (0.6 s, 20 frames at 33 fps) the level must be CLEAR/MILD/SEVERE/CLEAR."""
    out = _run_phases(video, seg, [("clear", 0), ("mild", 0.3), ("severe", 0.75), ("back", 0)])
    settle = int(np.ceil(0.6 * FPS)) + 1
    expect = {"clear": CLEAR, "mild": MILD, "severe": SEVERE, "back": CLEAR}
    for name, lvl in expect.items():
        levels = [l for n, l, _ in out if n == name]
        assert set(levels[settle:]) == {lvl}, (name, levels)
        assert levels[0] == (CLEAR if name == "clear" else
                             {"mild": CLEAR, "severe": MILD, "back": SEVERE}[name]), name


def test_dark_haze_severe_at_075_never_severe_at_03(video: np.ndarray) -> None:
    """Toward mid-grey 128 the bright real scenes lose less contrast at 30 %; it must
    never read SEVERE, and 75 % must."""
    out = _run_phases(video, (600, 700), [("clear", 0), ("mild", 0.3), ("severe", 0.75)], haze=128.0)
    assert SEVERE not in [l for n, l, _ in out if n == "mild"]
    assert [l for n, l, _ in out if n == "severe"][25:] == [SEVERE] * 75


def test_single_bad_frame_and_short_bursts_do_not_flip_the_level(video: np.ndarray) -> None:
    m = ViewQualityMonitor()
    levels = []
    black = np.zeros_like(video[0])
    for k, i in enumerate(range(600, 700)):
        t = k / FPS
        img = video[i]
        if k in (45, 60):
            img = black                         # single dropped frames
        elif 70 <= k < 70 + int(0.5 * FPS):
            img = _fog(img, 0.9)               # a 0.5 s burst of dense haze
        levels.append(m.update(img, t).level)
    assert set(levels) == {CLEAR}


def test_black_screen_goes_severe(video: np.ndarray) -> None:
    m = ViewQualityMonitor()
    for k in range(60):
        m.update(video[600 + k], k / FPS)
    black = np.zeros_like(video[0])
    s = None
    for k in range(60, 100):
        s = m.update(black, k / FPS)
    assert s.level == SEVERE and "no visible field" in s.reason


def test_fixed_reference_needs_no_warm_up(video: np.ndarray) -> None:
    a = vq.analyse(video[650])
    m = ViewQualityMonitor(ViewQualityParams(reference_focus=a.focus, reference_contrast=a.contrast))
    s = m.update(video[650], 0.0)
    assert s.visibility == pytest.approx(1.0) and "warming" not in s.reason
    for k in range(1, 30):
        s = m.update(_fog(video[650], 0.75), k / FPS)
    assert s.level == SEVERE


def test_warm_up_then_levels(video: np.ndarray) -> None:
    m = ViewQualityMonitor()
    s = m.update(video[600], 0.0)
    assert s.level == CLEAR and "warming" in s.reason and np.isnan(s.visibility)


def test_time_backwards_resets_and_gap_restarts_windows(video: np.ndarray) -> None:
    blob = Blob()
    m = ViewQualityMonitor()
    for k in range(50):
        s = m.update(blob(video[600 + k]), k / FPS)
    assert s.contaminated
    s = m.update(blob(video[650]), 5.0)  # 3.5 s gap: persistence window restarts
    assert "gap" in s.reason and not s.contaminated
    s = m.update(video[641], 1.0)        # time went backwards: full reset
    assert "backwards" in s.reason and s.level == CLEAR


def test_resolution_change_mid_stream(video: np.ndarray) -> None:
    m = ViewQualityMonitor()
    for k in range(40):
        m.update(video[600 + k], k / FPS)
    s = m.update(cv2.resize(video[640], (640, 480)), 40 / FPS)
    assert s.level == CLEAR and np.isfinite(s.focus)


def test_rendered_like_frames(video: np.ndarray) -> None:
    """A 640x480 frame with synthetic texture (like a pybullet render): fog works too."""
    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (480, 640, 3)).astype(np.float32), (0, 0), 3)
    base = np.clip((base - base.mean()) * 4 + 140, 0, 255)
    tint = np.array([1.0, 0.55, 0.5], np.float32)
    m = ViewQualityMonitor()
    levels = []
    for k in range(150):
        shifted = np.roll(base, k, axis=1) * tint
        img = np.clip(shifted, 0, 255).astype(np.uint8)
        if k >= 60:
            img = _fog(img, 0.75)
        levels.append(m.update(img, k / 30.0).level)
    assert set(levels[:60]) == {CLEAR}
    assert set(levels[60 + 20:]) == {SEVERE}


def test_speed_256_and_640x480(video: np.ndarray) -> None:
    """Loose bound (shared 2-core machine); the report quotes the measured numbers."""
    res = {}
    for name, img in (("256", video[500]), ("640x480", cv2.resize(video[500], (640, 480)))):
        m = ViewQualityMonitor()
        m.update(img, 0.0)
        n = 60
        t0 = time.perf_counter()
        for i in range(1, n + 1):
            m.update(img, i / 30.0)
        res[name] = (time.perf_counter() - t0) / n * 1e3
    print(f"view-quality monitor ms/frame: {res}")
    assert res["256"] < 40 and res["640x480"] < 60


# ---------------------------------------------------------------- contamination: still views, coverage, grading

SIM_W, SIM_H, SIM_FPS = 320, 240, 30.0


@pytest.fixture(scope="module")
def still_sim_frames() -> list[np.ndarray]:
    """3.6 s of the real renderer with the camera at rest (dwell scenario: the tool moves a little)."""
    from lapcam_nodes.core.camera import CameraModel
    from sim.world import SimWorld, WorldConfig

    w = SimWorld(WorldConfig.from_yaml(camera=CameraModel(SIM_W, SIM_H), scenario="dwell", texture_size=512,
                                       tissue_seed=3))
    frames = []
    try:
        for _ in range(int(3.6 * SIM_FPS)):
            frames.append(w.render())
            w.step(1.0 / SIM_FPS, None)
    finally:
        w.close()
    return frames


def _splatter(kind: str, share: float, t_on: float):
    """A renderer splatter covering ``share`` of the image (alpha >= 0.5), as eval_cleaning.py calibrates it."""
    import importlib.util

    from sim.effects import LensContamination, Splatter

    spec = importlib.util.spec_from_file_location("eval_cleaning", ROOT / "scripts" / "eval_cleaning.py")
    ev = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ev)
    arg, got = ev.calibrated_splatter(kind, share, t_on, SIM_W, SIM_H)
    assert abs(got - share) < 0.01
    return LensContamination([Splatter(t_on, kind, arg, seed=3)], SIM_W, SIM_H), got


def _run(frames, lens, fps=SIM_FPS, params=None):
    m = ViewQualityMonitor(params)
    return [m.update(lens.apply(f, k / fps) if lens is not None else f, k / fps) for k, f in enumerate(frames)]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["blood", "fat"])
def test_still_view_splatter_flagged_without_motion(still_sim_frames, kind) -> None:
    """A 20 % splatter landing in a still rendered view (the old motion gate never saw it):
    nothing before it lands, CONTAMINATED within 1 s, and S_cont near the share covered."""
    t_on = 2.5
    lens, share = _splatter(kind, 0.20, t_on)
    out = _run(still_sim_frames, lens)
    t = np.array([s.t for s in out])
    s_cont = np.array([s.contamination for s in out])
    assert s_cont[t < t_on].max() < ViewQualityParams().tau_report
    flagged = t[(t >= t_on) & np.array([s.level == CONTAMINATED for s in out])]
    assert flagged.size and flagged[0] - t_on <= 1.0, kind
    assert np.all(np.array([s.level for s in out])[t >= flagged[0]] == CONTAMINATED)
    assert 0.6 * share <= s_cont[-1] <= 1.2 * share, (kind, s_cont[-1], share)


@pytest.mark.timeout(60)
def test_still_view_small_splatter_reported_not_withdrawn(still_sim_frames) -> None:
    """Graded: 10 % of the view is reported (S_cont >= tau_report, said in the reason), never CONTAMINATED."""
    lens, share = _splatter("blood", 0.10, 2.5)
    out = _run(still_sim_frames, lens)
    p = ViewQualityParams()
    last = out[-1]
    assert last.reported and p.tau_report <= last.contamination < p.tau_cont
    assert "lens contamination" in last.reason and "reported" in last.reason
    assert all(s.level != CONTAMINATED for s in out)
    assert not any(s.reported for s in out if s.t < 2.5)


@pytest.mark.timeout(60)
def test_still_real_view_is_not_contamination_until_a_blob_lands(video: np.ndarray) -> None:
    """A real frame held still (fresh sensor noise each frame) for 4 s: its smooth regions
    are not contamination; a soft-edged blob (12 px ramp, partly see-through rim) landing
    then is flagged within 1 s, and S_cont is close to the share it covers."""
    rng = np.random.default_rng(5)
    base = video[600].astype(np.float32)
    yy, xx = np.mgrid[:256, :256]
    r = np.sqrt(0.18 * 256 * 256 / np.pi)
    alpha = np.clip((r - np.hypot(xx - 150, yy - 110)) / 12 + 0.5, 0, 1)[..., None]
    colour = np.array([150, 40, 40], np.float32)
    frames = []
    for k in range(int(5.5 * FPS)):
        img = base + rng.normal(0, 1.5, base.shape)
        if k / FPS >= 4.0:
            img = img * (1 - alpha) + (colour + rng.normal(0, 1.5, base.shape)) * alpha
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    out = _run(frames, None, fps=FPS)
    t = np.array([s.t for s in out])
    s_cont = np.array([s.contamination for s in out])
    assert s_cont[t < 4.0].max() < ViewQualityParams().tau_report
    lvl = np.array([s.level for s in out])
    first = t[(t >= 4.0) & (lvl == CONTAMINATED)]
    assert first.size and first[0] - 4.0 <= 1.0
    share = float((alpha[..., 0] >= 0.5).mean())
    assert abs(s_cont[-1] - share) <= 0.25 * share, (s_cont[-1], share)


@pytest.mark.timeout(60)
def test_lens_cleaned_forgets_the_blob(still_sim_frames) -> None:
    """After lens_cleaned() (the wipe) the clean still view reads clean again and stays so."""
    lens, _ = _splatter("blood", 0.3, 2.4)
    m = ViewQualityMonitor()
    for k, f in enumerate(still_sim_frames[:100]):
        s = m.update(lens.apply(f, k / SIM_FPS), k / SIM_FPS)
    assert s.level == CONTAMINATED
    m.lens_cleaned()
    for k, f in enumerate(still_sim_frames[:60]):
        s = m.update(f, (100 + k) / SIM_FPS)
        assert s.contamination < ViewQualityParams().tau_report and not s.contaminated


@pytest.mark.timeout(60)
def test_supervisor_yaml_documents_the_defaults() -> None:
    """config/supervisor.yaml's view_quality section is what the node and the parser run with."""
    from lapcam_nodes.core.params import from_flat, ros_params

    flat = ros_params(ROOT / "config" / "supervisor.yaml")
    keys = [k for k in flat if k.startswith("view_quality.")]
    assert {"view_quality.tau_report", "view_quality.tau_cont", "view_quality.tau_cont_exit"} <= set(keys)
    d = ViewQualityParams()
    for k in keys:
        assert flat[k] == getattr(d, k.split(".", 1)[1]), k
    assert from_flat(ViewQualityParams, flat, "view_quality.") == d
    with pytest.raises(ValueError, match="unknown"):
        from_flat(ViewQualityParams, {"view_quality.tau_count": 0.1}, "view_quality.")
    with pytest.raises(ValueError):
        ViewQualityParams(tau_report=0.2, tau_cont=0.13)
