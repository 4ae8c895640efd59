"""The parser's speed-ups give the same numbers as the code they replaced (bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest

from lapcam_nodes.core import tool_tracker
from lapcam_nodes.core.tool_tracker import TrackerParams
from lapcam_nodes.core.view_quality import ViewQualityMonitor, ViewQualityParams, analyse
from offline.events.signals import _mean_u8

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


def test_mean_u8_matches_numpy():
    rng = np.random.default_rng(1)
    for shape in [(256, 341, 3), (64, 85, 3), (5, 7, 3)]:
        a = rng.integers(0, 256, shape, dtype=np.uint8)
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


def test_npstats_median_percentile_bit_identical_to_numpy():
    from lapcam_nodes.core import npstats

    rng = np.random.default_rng(11)
    arrays = []
    for n in list(range(1, 12)) + [99, 100, 4000, 4001]:
        arrays += [rng.random(n).astype(np.float32), rng.normal(size=n), rng.integers(-50, 50, n),
                   np.round(rng.random(n) * 4).astype(np.float32)]          # ties
    nan = rng.random(30)
    nan[[3, 17]] = np.nan
    arrays += [nan, nan.astype(np.float32), np.full(5, np.nan)]
    for a in arrays:
        m = np.median(a)
        got = npstats.median(a)
        assert (np.isnan(m) and np.isnan(got)) or (got == m and np.asarray(got).dtype == np.asarray(m).dtype), a
        for q in (0, 5, 25, 33.3, 50, 75, 90, 95, 99.9, 100):
            ref = np.percentile(a, q)
            got = npstats.percentile(a, q)
            assert (np.isnan(ref) and np.isnan(got)) or (got == ref and np.asarray(got).dtype == ref.dtype), (a, q)


def _image_msg(h: int, w: int, frame_id: str, seed: int):
    from sensor_msgs.msg import Image

    rng = np.random.default_rng(seed)
    m = Image()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345678901
    m.header.frame_id = frame_id
    m.height, m.width, m.encoding, m.step = h, w, "rgb8", 3 * w + 2     # padded rows
    m.data = rng.integers(0, 256, h * (3 * w + 2), dtype=np.uint8).tobytes()
    return m


def test_fastcdr_reads_what_rclpy_reads():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image, JointState

    from lapcam_nodes.bag.cdr import cdr_image_rgb8, cdr_joint_state
    from lapcam_nodes.image_codec import image_to_rgb
    from lapcam_nodes.bag.cdr_read import read_image, read_joint_state, same_fields

    for fid in ("", "c", "cam", "camera_optical"):          # every string alignment
        m = _image_msg(7, 5, fid, len(fid))
        data = serialize_message(m)
        fast = read_image(data)
        assert same_fields(fast, deserialize_message(data, Image))
        assert np.array_equal(image_to_rgb(fast), image_to_rgb(m))
        rgb = np.random.default_rng(3).integers(0, 256, (4, 6, 3), dtype=np.uint8)
        data = cdr_image_rgb8(1_500_000_000, fid, rgb)
        assert np.array_equal(image_to_rgb(read_image(data)), rgb)
        for names in ([], ["j1"], ["joint1", "j2", "joint_three"]):
            js = JointState()
            js.header.stamp.sec, js.header.stamp.nanosec = 3, 4
            js.header.frame_id = fid
            js.name = names
            js.position = [0.1 * k - 1.0 for k in range(len(names))]
            js.velocity = [1.0] * len(names)
            for data in (serialize_message(js), cdr_joint_state(3_000_000_004, names, js.position, js.velocity)):
                fast = read_joint_state(data)
                ref = deserialize_message(data, JointState)
                assert fast.name == list(ref.name) and fast.position == list(ref.position)
                assert (fast.header.stamp.sec, fast.header.stamp.nanosec) == (3, 4)
    with pytest.raises(ValueError):
        read_image(serialize_message(_image_msg(7, 5, "x", 0))[:-10])       # cut short
    with pytest.raises(ValueError):
        read_image(b"\x00\x00\x00\x00" + bytes(40))                        # big-endian: not read here


def test_tool_mask_dilated_in_its_box_equals_the_whole_image():
    import cv2

    from offline.events.signals import SignalExtractor

    ex = SignalExtractor()
    W, H = 341, 256
    ex.work_size = (W, H)
    ex._setup_grid(W, H)
    a = analyse(np.full((H, W, 3), 200, np.uint8))
    k = 2 * ex.p.tool_dilate_px + 1
    kern = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    for poly in ([[0, 0], [30, 2], [5, 40]], [[300, 200], [340, 255], [320, 255]], [[100, 100], [140, 110], [120, 150]]):
        c = np.asarray(poly, float)
        maps = ex._frame_maps(a, [c])
        full = np.zeros((H, W), np.uint8)
        cv2.fillPoly(full, [np.round(c).astype(np.int32).reshape(-1, 1, 2)], 1)
        full = cv2.dilate(full, kern)
        G = ex._grid
        assert np.array_equal(maps["tool"], full[G["iy"], G["ix"]].astype(bool))


def test_flow_grid_is_the_view_quality_map():
    """The flow grid points are the map cells' centres (the monitor's maps are its masks),
    and the strided sampling reads the pixels under them."""
    from offline.events.signals import SignalExtractor

    ex = SignalExtractor()
    for W, H in ((341, 256), (256, 256), (343, 257)):
        ex._setup_grid(W, H)
        G = ex._grid
        a = analyse(np.full((H, W, 3), 200, np.uint8))
        assert G["shape"] == a.roi.shape == a.texture.shape
        img = np.arange(H * W).reshape(H, W)
        assert np.array_equal(ex._at_grid(img), img[G["iy"], G["ix"]])


def test_tracker_on_recorded_frame_gives_working_pixels():
    """tracker_on_input (the tracker resizes the recorded frame itself) and the older path
    (the tracker on the 341x256 working image) see the same instrument at the same working
    pixels, to a pixel or two (one resampling instead of two)."""
    from offline.events.params import SignalParams
    from offline.events.signals import extract_signals
    from offline.events.synthetic import SynthEvent, SynthSpec, render

    spec = SynthSpec(duration=2.0, fps=15.0, size=(320, 240), seed=5,
                     events=[SynthEvent("interaction", 0.3, 1.7)])
    frames = list(render(spec))
    a = extract_signals(frames, SignalParams(tracker_on_input=True))
    b = extract_signals(frames, SignalParams(tracker_on_input=False))
    assert a.work_size == b.work_size == (341, 256)
    both = a.tip_visible & b.tip_visible
    assert both.sum() >= 0.8 * max(a.tip_visible.sum(), b.tip_visible.sum()) > 10
    assert np.nanmax(np.abs(a.tip_u[both] - b.tip_u[both])) < 3.0
    assert np.nanmax(np.abs(a.tip_v[both] - b.tip_v[both])) < 3.0


def test_pose_source_is_the_kinematics_camera_pose():
    """The parser's forward kinematics of the camera frame alone (no Jacobians) gives
    ScopeKinematics' camera pose; one model per (URDF, joints) in a process."""
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from offline.events.kinematic_depth import pose_source

    kin = ScopeKinematics()
    names = list(reversed(kin.joint_names))           # a permuted joint order too
    ps = pose_source(None, names)
    assert pose_source(None, names) is ps
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = rng.uniform(np.maximum(kin.lower, -2.0), np.minimum(kin.upper, 2.0))
        kin.update(q)
        R, p = ps.pose(q[::-1])
        assert np.allclose(R, kin.R_cam, atol=1e-12) and np.allclose(p, kin.p_cam, atol=1e-12)
    with pytest.raises(ValueError):
        ps.pose(np.zeros(len(names) + 1))


def test_heap_allocations_on_glibc():
    """The workers' malloc reset (Dask's nanny sets MALLOC_TRIM_THRESHOLD_) applies on glibc."""
    import platform

    from offline.events.parallel import _heap_allocations

    ok = _heap_allocations()
    assert ok == (platform.system() == "Linux" and platform.libc_ver()[0] == "glibc")
