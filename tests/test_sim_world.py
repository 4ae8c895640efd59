"""Simulator core: camera model vs renderer, home pose, commands, limits, scenarios.

Why these: the controller and the tool tracker trust the simulator as ground truth,
so its projection must match its pictures to the pixel, its home pose must sit on
the trocar, and bad commands must never move the arm.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pybullet as pb
import pytest

from lapcam_nodes.core.camera import CameraModel
from sim.scenario import SCENARIOS, make_scenario
from sim.world import DEFAULT_CAMERA_YAML, SimWorld, WorldConfig, matrix_from_quat as _matrix_from_quat


@pytest.fixture(scope="module")
def world():
    w = SimWorld(WorldConfig.from_yaml(scenario="sweep", seed=0))
    yield w
    w.close()


def _fresh(**kw) -> SimWorld:
    return SimWorld(WorldConfig.from_yaml(**kw))


# --------------------------------------------------------------------------- camera model
def test_camera_model_intrinsics_and_params():
    import yaml

    cam = CameraModel.from_params(yaml.safe_load(open(DEFAULT_CAMERA_YAML)))
    assert (cam.width, cam.height, cam.vertical_fov_deg, cam.near_clip, cam.far_clip) == (640, 480, 60.0, 0.002, 0.6)
    f = 240.0 / math.tan(math.radians(30.0))
    assert np.allclose(cam.K, [[f, 0, 320], [0, f, 240], [0, 0, 1]])
    assert np.allclose(cam.project([0.0, 0.0, 1.0]), [320, 240])
    pts = np.array([[0.01, -0.02, 0.1], [-0.03, 0.01, 0.07]])
    uv = cam.project(pts)
    assert uv.shape == (2, 2)
    assert np.allclose(cam.unproject(uv, pts[:, 2]), pts)
    assert CameraModel.from_params({"ros__parameters": {"width": 320, "height": 240}}).fy == pytest.approx(f / 2)


def _sphere_centroids(w: SimWorld, cam: CameraModel, pts_cam: np.ndarray) -> np.ndarray:
    """Add bright green spheres at camera-frame points, render, return their colour centroids."""
    T = w.camera_pose_matrix()
    cid = w.client_id
    bodies = []
    vs = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.0012, rgbaColor=[0, 1, 0, 1], physicsClientId=cid)
    for p in pts_cam:
        pw = T[:3, :3] @ p + T[:3, 3]
        bodies.append(pb.createMultiBody(0, -1, vs, basePosition=pw.tolist(), physicsClientId=cid))
    try:
        img = w.render(cam).astype(int)
    finally:
        for b in bodies:
            pb.removeBody(b, physicsClientId=cid)
    green = (img[..., 1] > 60) & (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 40)
    out = []
    for uv in cam.project(pts_cam):
        v, u = np.nonzero(green)
        near = (np.abs(u - uv[0]) < 40) & (np.abs(v - uv[1]) < 40)
        assert near.sum() > 10, "sphere not found in the image"
        out.append([u[near].mean(), v[near].mean()])
    return np.array(out)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("size", [(640, 480), (320, 240)])
def test_projection_matches_rendering(world, size):
    cam = world.camera.scaled(*size)
    # Points well in front of the tissue, away from the instrument (centre, lower left).
    pts = np.array([[0.018, -0.012, 0.045], [-0.015, -0.016, 0.05], [0.02, 0.014, 0.05],
                    [0.0, -0.022, 0.05], [0.026, 0.0, 0.045]])
    found = _sphere_centroids(world, cam, pts)
    err = np.linalg.norm(found - cam.project(pts), axis=1)
    print(f"\nprojection vs render at {size}: max {err.max():.3f} px")
    assert err.max() < 1.0 * size[0] / 640 + 0.25


# --------------------------------------------------------------------------- home pose / truth
def test_home_pose_truth(world):
    tr = world.truth()
    assert tr.t == 0.0
    assert tr.rcm_error_mm < 0.1
    assert tr.lambda_ratio == pytest.approx(0.55, abs=1e-3)
    assert np.allclose(tr.trocar, [0.65, 0.0, 0.15])
    assert np.linalg.norm(tr.rcm_point - tr.trocar) * 1e3 == pytest.approx(tr.rcm_error_mm)
    pos, quat = tr.camera_pose
    assert pos.shape == (3,) and quat.shape == (4,) and abs(np.linalg.norm(quat) - 1) < 1e-9
    axis = _matrix_from_quat(quat)[:, 2]
    assert np.degrees(np.arccos(-axis[2])) == pytest.approx(22.0, abs=0.5)  # 22 deg from vertical
    assert 0.06 < tr.camera_tissue_clearance < 0.1
    assert world.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    assert np.allclose(world.q, [0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0])


def test_tip_in_view_at_start_of_sweep(world):
    tr = world.truth()
    assert tr.tip_in_view and not tr.tip_occluded
    assert 0.05 < tr.tip_depth < 0.09
    assert np.linalg.norm(tr.tip_uv - [320, 240]) < 80
    assert world.camera.in_image(tr.tip_uv)
    assert np.allclose(tr.tool_tip_world, world.scenario.tip_position(0.0))
    # The axis points from the tip up toward the instrument port in the wall.
    assert tr.tool_axis_world[2] > 0.5
    assert np.allclose(np.cross(world.port - tr.tool_tip_world, tr.tool_axis_world), 0, atol=1e-12)


def test_render_shapes_and_instrument_colours(world):
    img, depth, mask = world.render_with_labels(world.camera.scaled(320, 240))
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert depth.shape == (240, 320) and mask.shape == (240, 320)
    assert 0.01 < mask.mean() < 0.5                       # instrument visible, not filling the view
    tissue = img[~mask].astype(int)
    assert np.mean(tissue[:, 0] > tissue[:, 2] + 20) > 0.9  # reddish tissue everywhere else
    assert 0.04 < np.median(depth[~mask]) < 0.12           # tissue about 80 mm away
    full = world.render()
    assert full.shape == (480, 640, 3) and full.dtype == np.uint8


# --------------------------------------------------------------------------- commands
def test_nan_and_malformed_commands_are_rejected():
    w = _fresh(scenario="dwell")
    try:
        q0 = w.q
        for bad in ([np.nan] * 7, [0.1, 0, 0, np.inf, 0, 0, 0], [0.1] * 6, "garbage"):
            w.step(0.01, bad)
        assert w.rejected_commands == 4
        assert np.array_equal(w.q, q0)
        assert w.t == pytest.approx(0.04)
        w.step(0.01, None)  # no command: hold, not a rejection
        assert w.rejected_commands == 4 and np.array_equal(w.q, q0)
        w.step(0.01, np.full(7, 0.1))
        assert np.allclose(w.q - q0, 0.001)
        with pytest.raises(ValueError):
            w.step(float("nan"), np.zeros(7))
    finally:
        w.close()


def test_velocity_and_position_limits_clamp():
    w = _fresh(scenario="dwell")
    try:
        q = w.q
        q[1] = w.upper[1] - 0.001
        w.set_q(q)
        applied = w.step(0.01, np.full(7, 10.0))
        assert w.saturated_commands == 1
        assert applied[1] == pytest.approx(0.1)                       # stopped at the position limit
        assert np.allclose(np.delete(applied, 1), np.delete(w.velocity_limits, 1))
        for _ in range(300):
            w.step(0.01, np.full(7, 10.0))
        assert np.allclose(w.q, w.upper) and np.all(w.q <= w.upper)
        for _ in range(600):
            w.step(0.01, np.full(7, -10.0))
        assert np.allclose(w.q, w.lower)
        assert np.allclose(w.qdot, 0.0)
    finally:
        w.close()


def test_commanded_motion_integrates_and_moves_camera():
    w = _fresh(scenario="dwell")
    try:
        p0 = w.truth().camera_pose[0]
        qd = np.array([0.02, -0.01, 0.0, 0.03, 0.0, -0.02, 0.05])
        q0 = w.q
        for _ in range(50):
            w.step(0.004, qd)
        assert np.allclose(w.q, q0 + 0.2 * qd)
        assert np.linalg.norm(w.truth().camera_pose[0] - p0) > 1e-3
        assert w.t == pytest.approx(0.2)
    finally:
        w.close()


# --------------------------------------------------------------------------- determinism, several worlds
@pytest.mark.timeout(60)
def test_determinism_and_independent_worlds():
    a, b, c = _fresh(seed=3), _fresh(seed=3), _fresh(seed=4)
    try:
        cam = a.camera.scaled(160, 120)
        qd = np.array([0.01, 0.0, -0.01, 0.0, 0.02, 0.0, 0.0])
        for k in range(3):
            for _ in range(10):
                a.step(0.05, qd)
                b.step(0.05, qd)
            ta, tb = a.truth(), b.truth()
            assert np.array_equal(a.render(cam), b.render(cam))
            assert np.array_equal(ta.tool_tip_world, tb.tool_tip_world) and np.array_equal(ta.q, tb.q)
            assert ta.tip_uv.tolist() == tb.tip_uv.tolist() and ta.rcm_error_mm == tb.rcm_error_mm
        # The third world was never stepped; another seed gives another path.
        assert c.t == 0.0 and np.array_equal(c.q, np.asarray(c.cfg.initial_q))
        ts = np.linspace(0, 30, 61)
        assert max(np.linalg.norm(a.scenario.tip_position(t) - c.scenario.tip_position(t)) for t in ts) > 0.005
    finally:
        a.close()
        b.close()
    assert c.truth().rcm_error_mm < 0.1  # still alive after the others closed
    c.close()
    c.close()  # idempotent


# --------------------------------------------------------------------------- config
def test_from_yaml_and_view_angle():
    cfg = WorldConfig.from_yaml(seed=5)
    assert cfg.seed == 5 and cfg.trocar_xyz == (0.65, 0.0, 0.15) and cfg.lambda_initial == 0.55
    assert cfg.resolved_urdf().name == "er7pro_scope.urdf" and cfg.camera.width == 640
    with pytest.raises(TypeError):
        WorldConfig.from_yaml(no_such_field=1)
    w = SimWorld(WorldConfig.from_yaml(view_angle_deg=30.0, scenario="dwell"))
    try:
        assert w.cfg.resolved_urdf().name == "er7pro_scope_30deg.urdf"
        tr = w.truth()
        assert tr.rcm_error_mm < 0.1 and tr.tip_in_view
    finally:
        w.close()
    with pytest.raises(ValueError, match="tilted"):
        SimWorld(WorldConfig.from_yaml(view_angle_deg=0.0, urdf_path="lapcam_nodes/description/urdf/er7pro_scope_30deg.urdf"))


# --------------------------------------------------------------------------- scenarios
@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_paths(world, name):
    sc = make_scenario(name, 11, world.anchor, world.tissue.height)
    assert sc.duration >= 60.0
    ts, P = sc.sample(0.002)
    steps = np.linalg.norm(np.diff(P, axis=0), axis=1)
    assert steps.max() < 0.002                                   # continuous (< 1 m/s everywhere)
    for t in ts[::997]:
        assert np.allclose(sc.tip_position(t), P[int(round(t / 0.002))], atol=1e-12)
    r = np.linalg.norm(P[:, :2] - world.anchor[:2], axis=1)
    assert r.max() < 0.06                                        # stays near the view centre
    hover = P[:, 2] - world.tissue.height(P[:, 0], P[:, 1])
    assert hover.min() >= 0.001 - 1e-12 and hover.max() < 0.02   # on / just above the tissue
    again = make_scenario(name, 11, world.anchor, world.tissue.height)
    assert all(np.array_equal(again.tip_position(t), sc.tip_position(t)) for t in (0.0, 7.3, 41.0, 1e4))


def test_sweep_content_and_static_camera_loses_tip(world):
    sc = world.scenario
    kinds = {s.kind for s in sc.segments}
    assert kinds == {"sweep", "dwell", "dissect", "jump"}
    for s in sc.segments:
        if s.kind == "dissect":
            assert 2.0 <= s.freq <= 4.0 and 0.002 <= 2 * s.amp <= 0.006
        if s.kind == "jump":
            assert 0.2 <= s.duration <= 0.4
    # Static camera at home: the tip leaves the image for a while and comes back.
    T = world.camera_pose_matrix()
    ts, P = sc.sample(0.1)
    pc = (P - T[:3, 3]) @ T[:3, :3]
    inside = world.camera.in_image(world.camera.project(pc)) & (pc[:, 2] > 0)
    print(f"\nsweep: {sc.duration:.1f} s, tip outside the static home view {100 * (1 - inside.mean()):.1f}% of the time")
    assert inside[0] and 0.05 < 1 - inside.mean() < 0.5 and inside[-1]


def _aim(w: SimWorld, target: np.ndarray, iters: int = 60) -> None:
    """Damped least squares: keep the shaft on the trocar, put the camera axis through target."""
    def err(q: np.ndarray) -> np.ndarray:
        w.set_q(q)
        tr = w.truth()
        c, quat = tr.camera_pose
        f = _matrix_from_quat(quat)[:, 2]
        d = target - c
        return np.concatenate([tr.trocar - tr.rcm_point, d - f * (f @ d), [0.2 * (tr.lambda_ratio - 0.55)]])

    q = w.q
    for _ in range(iters):
        e = err(q)
        J = np.column_stack([(err(q + dq) - e) / 1e-6 for dq in np.eye(7) * 1e-6])
        q = q - J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(J.shape[0]), e)
    w.set_q(q)


@pytest.mark.timeout(60)
def test_sweep_excursions_reachable_by_a_following_camera(world):
    """The farthest point of the sweep can be centred while the shaft stays on the trocar."""
    sc = world.scenario
    ts, P = sc.sample(0.05)
    k = int(np.argmax(np.linalg.norm(P[:, :2] - world.anchor[:2], axis=1)))
    w = _fresh(scenario="sweep", seed=0)
    try:
        tip = P[k]
        _aim(w, tip)
        tr = w.truth()
        c, quat = tr.camera_pose
        pc = _matrix_from_quat(quat).T @ (tip - c)
        uv = w.camera.project(pc)
        assert tr.rcm_error_mm < 0.5 and np.linalg.norm(uv - [320, 240]) < 20
        assert np.all(w.q > w.lower) and np.all(w.q < w.upper) and tr.camera_tissue_clearance > 0.03
    finally:
        w.close()


# --------------------------------------------------------------------------- performance
@pytest.mark.timeout(60)
def test_bench_prints_speeds(world, capsys):
    res = {}
    for size in ((640, 480), (320, 240)):
        cam = world.camera.scaled(*size)
        world.render(cam)
        t0, c0 = time.perf_counter(), time.process_time()
        n = 5
        for _ in range(n):
            world.render(cam)
        res[size] = (n / (time.perf_counter() - t0), n / (time.process_time() - c0))
    w = _fresh(scenario="sweep")
    try:
        t0 = time.perf_counter()
        for i in range(500):
            w.step(0.002, np.full(7, 0.01 if i % 2 else -0.01))
        step_us = (time.perf_counter() - t0) / 500 * 1e6
        t0 = time.perf_counter()
        for _ in range(100):
            w.truth()
        truth_us = (time.perf_counter() - t0) / 100 * 1e6
    finally:
        w.close()
    with capsys.disabled():
        for size, (fps, cpu_fps) in res.items():
            print(f"\n[sim bench] render {size[0]}x{size[1]}: {fps:.1f} fps wall ({cpu_fps:.1f} fps of CPU time)", end="")
        print(f"\n[sim bench] step {step_us:.0f} us, truth {truth_us:.0f} us")
    assert all(fps > 0 for fps, _ in res.values())


def test_spread_scripts_both_instruments_apart_and_together():
    from sim.scenario import second_tool_scenario

    w = _fresh(scenario="spread", seed=0)
    try:
        assert w.second_bodies and isinstance(w.second_path, type(w.scenario))
        assert second_tool_scenario("sweep", 0, w.anchor) is None
        gaps = []
        for t in (0.0, 10.0, 20.0):
            gaps.append(float(np.linalg.norm(w.scenario.tip_position(t) - w.second_path.tip_position(t))))
        assert gaps[0] < 0.03 and gaps[1] > 0.1 and gaps[2] < 0.03      # together, 110 mm apart, together
        tr = w.truth()
        assert tr.second_present and tr.second_tip_uv is not None
    finally:
        w.close()
