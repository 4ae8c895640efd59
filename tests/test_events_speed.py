"""The parser's speed-ups give the same numbers as the code they replaced (bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest

from lapcam_nodes.core import tool_tracker
from lapcam_nodes.core.tool_tracker import TrackerParams
from lapcam_nodes.core.view_quality import ViewQualityMonitor, ViewQualityParams, analyse
from offline.events.signals import _max3, _mean_u8, _min3

pytestmark = pytest.mark.timeout(120)


def _frames(n: int, h: int = 256, w: int = 341, seed: int = 0) -> list[np.ndarray]:
    """Textured frames with a drifting smooth patch, a dark corner and a slow haze."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (h + 40, w + 40, 3), dtype=np.uint8)
    out = []
    for i in range(n):
        f = base[i % 40:i % 40 + h, (2 * i) % 40:(2 * i) % 40 + w].astype(np.float32)
        f[10:40, 20 + i % 30:60 + i % 30] = 150.0                 # smooth blob
        f[:12, :12] = 0.0                                          # a dark corner
        f = f * (1.0 - 0.5 * (i % 20) / 20.0) + 60.0 * (i % 20) / 20.0
        out.append(np.clip(f, 0, 255).astype(np.uint8))
    return out


def test_channel_max_min_and_mean_match_numpy():
    rng = np.random.default_rng(1)
    for shape in [(256, 341, 3), (64, 85, 3), (5, 7, 3)]:
        a = rng.integers(0, 256, shape, dtype=np.uint8)
        assert np.array_equal(_max3(a), a.max(axis=2))
        assert np.array_equal(_min3(a), a.min(axis=2))
        g = np.ascontiguousarray(a[..., 1])
        assert _mean_u8(g) == float(g.mean())           # bit-identical, not approximately


def test_analyse_fast_grey_matches_float_formula():
    """(Frames at the working size: no resize.) The uint8 fast path computes grey / brightest
    from planes: same F, C, mean and maps
    as the original interleaved float arithmetic (reproduced here)."""
    for img in _frames(6, seed=3):
        a = analyse(img)
        im = img.astype(np.float32)
        r, g, b = im[..., 0], im[..., 1], im[..., 2]
        grey_ref = 0.299 * r + 0.587 * g + 0.114 * b
        cs = ViewQualityParams().map_cell_px
        H, W = grey_ref.shape
        grey_ref = grey_ref[:H // cs * cs, :W // cs * cs]
        if a.fov_fraction >= ViewQualityParams().min_fov_fraction:
            ref_mu = grey_ref[np.repeat(np.repeat(a.roi, cs, 0), cs, 1)].mean()
        else:
            ref_mu = grey_ref.mean()
        assert a.mean_grey == float(ref_mu)
        bgr = analyse(np.ascontiguousarray(img[..., ::-1]), ViewQualityParams(channel_order="bgr"))
        for f in ("focus", "contrast", "mean_grey", "fov_fraction"):
            assert getattr(a, f) == getattr(bgr, f)
        assert np.array_equal(a.degraded, bgr.degraded) and np.array_equal(a.weak, bgr.weak)


def test_monitor_baseline_cache_changes_nothing():
    """The cached baseline percentiles equal the ones recomputed at every frame."""
    p = ViewQualityParams(baseline_window_s=2.0, baseline_min_s=0.5)
    cached, fresh = ViewQualityMonitor(p), ViewQualityMonitor(p)
    frames = _frames(90, seed=5)
    for i, img in enumerate(frames):
        t = i / 15.0 if i != 60 else 100.0        # a jump: windows restart
        if i > 60:
            t = 100.0 + (i - 60) / 15.0
        fresh._baseline_refs = None                # force the recomputation
        a, b = cached.update(img, t), fresh.update(img, t)
        assert (a.visibility == b.visibility or (np.isnan(a.visibility) and np.isnan(b.visibility)))
        assert (a.focus_ref, a.contrast_ref, a.level) == (b.focus_ref, b.contrast_ref, b.level) \
            or (np.isnan(a.focus_ref) and np.isnan(b.focus_ref))


def _picture_box_numpy(dark: np.ndarray, p: TrackerParams):
    """The original NumPy implementation of tool_tracker._picture_box."""
    h, w = dark.shape
    cols = dark.mean(axis=0) >= p.bar_dark_share
    rows = dark.mean(axis=1) >= p.bar_dark_share

    def run(flags):
        n = int(np.argmin(flags)) if not flags.all() else flags.size
        return n if n >= 2 else 0

    x0, x1 = run(cols), w - run(cols[::-1])
    y0, y1 = run(rows), h - run(rows[::-1])
    if x1 - x0 < 0.25 * w or y1 - y0 < 0.25 * h:
        return 0, h, 0, w
    return y0, y1, x0, x1


def test_picture_box_matches_numpy():
    p = TrackerParams()
    rng = np.random.default_rng(7)
    for k in range(40):
        h, w = int(rng.integers(20, 260)), int(rng.integers(20, 340))
        dark = (rng.random((h, w)) < rng.random() * 0.3).astype(np.uint8)
        top, left = int(rng.integers(0, h // 3)), int(rng.integers(0, w // 3))
        dark[:top] = 1
        dark[:, :left] = 1
        if k % 3 == 0:
            dark[:] = 1
        assert tool_tracker._picture_box(dark, p) == _picture_box_numpy(dark, p)
