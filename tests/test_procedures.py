"""Simulated procedures with the expert operator: bags, sidecar, effects, expert behaviour.

One short procedure (28 s at 160 x 120, small texture) is generated once for the module;
the effect tests work on single rendered frames. Whole file: ~30-45 s on a quiet core.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from lapcam_nodes.core import view_quality as vq
from lapcam_nodes.core.camera import CameraModel
from sim.effects import LensContamination, SmokeEffect, SmokePuff, Splatter, deform_tissue
from sim.expert import STRATEGIES, ExpertOperator, ExpertParams, Observation
from sim.procedures import PRESS_HOVER, ProcedureConfig, build_script, depth_events, run_procedure
from sim.procedures import ScriptGeometry as _Geom
from sim.world import SimWorld, WorldConfig

W, H = 160, 120
DUR = 28.0
TASKS = ("suturing:7", "dissection:6", "contamination:13")
FAST_EXPERT = {"latency_s": 0.3, "contamination_delay_s": 0.5, "clean_s": 3.0, "clean_withdraw": 0.15}


def _cfg(duration: float = DUR, **kw) -> ProcedureConfig:
    base = dict(duration=duration, width=W, height=H, tasks=TASKS, texture_size=512, tissue_seed=3,
                expert_overrides=FAST_EXPERT)
    base.update(kw)
    return ProcedureConfig(**base)


@pytest.fixture(scope="module")
def proc(tmp_path_factory):
    out = tmp_path_factory.mktemp("procs")
    res = run_procedure(7, out, _cfg())
    return res


@pytest.fixture(scope="module")
def world():
    w = SimWorld(WorldConfig.from_yaml(camera=CameraModel(W, H), scenario="dwell", texture_size=512, tissue_seed=3,
                                       tissue_detail=0.12))
    yield w
    w.close()


# --------------------------------------------------------------------------- bag
@pytest.mark.timeout(240)
def test_bag_has_the_three_topics_at_their_rates(proc):
    from lapcam_nodes.bag import BagReader

    with BagReader(proc.bag) as r:
        assert r.topics() == {"/camera/image_raw": "sensor_msgs/msg/Image",
                              "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
                              "/joint_states": "sensor_msgs/msg/JointState"}
        counts: dict[str, int] = {}
        stamps: dict[str, list[int]] = {}
        first = {}
        for topic, _, t, msg in r.decoded():
            counts[topic] = counts.get(topic, 0) + 1
            stamps.setdefault(topic, []).append(t)
            first.setdefault(topic, msg)
    assert counts["/joint_states"] == int(DUR * 100)
    n_img = counts["/camera/image_raw"]
    assert abs(n_img - DUR * 15) <= 1 and counts["/camera/camera_info"] == n_img
    img, info, js = first["/camera/image_raw"], first["/camera/camera_info"], first["/joint_states"]
    assert (img.width, img.height, img.encoding) == (W, H, "rgb8") and len(img.data) == W * H * 3
    assert (info.width, info.height) == (W, H) and info.k[0] > 0
    assert list(js.name) == [f"joint{i}" for i in range(1, 8)] and len(js.position) == 7
    # Stamps are sim time from 0; images every 1/15 s (quantised to the 10 ms control tick).
    ts = np.array(stamps["/camera/image_raw"]) / 1e9
    assert ts[0] == 0.0 and ts[-1] < DUR and np.all(np.abs(np.diff(ts) - 1 / 15) <= 0.0101)
    assert (proc.bag / "truth.json").exists() and (proc.bag / "metadata.yaml").exists()


# --------------------------------------------------------------------------- sidecar
@pytest.mark.timeout(240)
def test_sidecar_has_every_scripted_event_type(proc):
    tr = json.loads((proc.bag / "truth.json").read_text())
    for key in ("seed", "duration", "fps", "resolution", "expert", "events", "strategies", "depth"):
        assert key in tr
    assert tr["seed"] == 7 and tr["duration"] == DUR and tr["fps"] == 15 and tr["resolution"] == [W, H]
    kinds = {(e["type"], e["subtype"]) for e in tr["events"]}
    assert {("interaction", "press"), ("interaction", "pull"), ("interaction", "dissect")} <= kinds
    assert ("visibility", "mild") in kinds          # the dissection's smoke puff
    cont = [e for e in tr["events"] if e["type"] == "contamination"]
    assert len(cont) == 1 and cont[0]["cleaned"] and cont[0]["t_e"] > cont[0]["t_s"]
    depth = {e["subtype"] for e in tr["events"] if e["type"] == "depth"}
    assert depth == {"advance", "retreat"}          # close-up for suturing, withdrawal for cleaning
    for e in tr["events"]:
        assert 0.0 <= e["t_s"] < e["t_e"] <= DUR
    # Strategies tile the procedure, directions are discrete, the cleaning is labelled.
    st = tr["strategies"]
    assert st[0]["t_s"] == 0.0 and st[-1]["t_e"] == DUR
    assert all(a["t_e"] == b["t_s"] for a, b in zip(st, st[1:]))
    assert all(s["strategy"] in STRATEGIES and set(s["direction"]) <= {-1, 0, 1} for s in st)
    phases = [s["phase"] for s in st if s["strategy"] == "contamination_withdrawal"]
    assert phases[:3] == ["withdraw", "clean", "reinsert"]
    assert any(s["strategy"] == "visibility_mild_retreat" and s["direction"][2] == -1 for s in st)
    # Cleaning ends the contamination while the scope is out.
    clean = next(s for s in st if s["phase"] == "clean")
    assert clean["t_s"] < cont[0]["t_e"] <= clean["t_e"] + 0.11
    assert len(tr["depth"]["t"]) == len(tr["depth"]["z"]) == proc.frames
    z = np.array([np.nan if v is None else v for v in tr["depth"]["z"]], float)
    assert 0.03 < np.nanmedian(z) < 0.12


@pytest.mark.timeout(240)
def test_sidecar_records_the_experts_response_per_event(proc):
    """Each truth event carries the strategy the expert answered it with (the evaluation label)."""
    from sim.procedures import event_responses

    tr = json.loads((proc.bag / "truth.json").read_text())
    for e in tr["events"]:
        assert e["response"] in STRATEGIES and e["response_cluster"] == f"C{STRATEGIES.index(e['response']) + 1}"
        assert abs(sum(e["response_shares"].values()) - 1.0) < 0.02     # the strategies tile the interval
    cont = next(e for e in tr["events"] if e["type"] == "contamination")
    assert cont["response"] == "contamination_withdrawal"
    assert any(e["response"] == "visibility_mild_retreat" for e in tr["events"] if e["type"] == "visibility")
    assert any(e["response"] in ("depth_approach", "contamination_withdrawal") for e in tr["events"]
               if e["type"] == "depth" and e["subtype"] == "advance")
    # a pure function of the sidecar: recomputing it gives the same labels
    assert [e["response"] for e in event_responses(tr["events"], tr["strategies"])] == \
        [e["response"] for e in tr["events"]]


@pytest.mark.timeout(240)
def test_expert_keeps_the_tool_in_view(proc):
    s = proc.truth["summary"]
    print(f"\nprimary tool in view: {s['primary_in_view_when_usable']:.3f} of usable frames, wall {proc.wall_s:.1f} s")
    assert s["primary_in_view_when_usable"] > 0.85


# --------------------------------------------------------------------------- determinism
@pytest.mark.timeout(120)
def test_same_seed_same_bag(tmp_path):
    cfg = _cfg(3.0, tasks=("suturing:3",))
    a = run_procedure(11, tmp_path / "a", cfg)
    b = run_procedure(11, tmp_path / "b", cfg)
    ma, mb = (next(r.bag.glob("*.mcap")).read_bytes() for r in (a, b))
    assert ma == mb
    ta, tb = (json.loads((r.bag / "truth.json").read_text()) for r in (a, b))
    ta["summary"].pop("wall_s"), tb["summary"].pop("wall_s")
    assert ta == tb


# --------------------------------------------------------------------------- effects
def test_smoke_lowers_contrast_and_focus(world):
    img = world.render()
    res = {}
    for kind, peak in (("mild", 0.3), ("severe", 0.7)):
        puff = SmokePuff(0.0, 0.5, 2.0, 2.0, peak, kind, seed=1)
        fx = SmokeEffect([puff], W, H)
        out = fx.apply(img, 1.0)  # at the peak
        assert out.shape == img.shape and out.dtype == np.uint8
        res[kind] = (vq.contrast(out), vq.focus(out))
        assert fx.apply(img, 10.0) is img             # after the puff: untouched
        ts, te = puff.interval()
        assert 0.0 < ts < 0.5 and 2.5 < te < 4.5
    c0, f0 = vq.contrast(img), vq.focus(img)
    print(f"\ncontrast clear {c0:.3f} mild {res['mild'][0]:.3f} severe {res['severe'][0]:.3f}")
    assert res["severe"][0] < 0.7 * c0 and res["mild"][0] < 0.95 * c0 and res["severe"][0] < res["mild"][0]
    assert res["severe"][1] < res["mild"][1] < f0


def test_contamination_is_static_in_image_space(world):
    spl = Splatter(0.5, "blood", 0.25, seed=3, centre=(0.5, 0.5))
    lens = LensContamination([spl], W, H)
    w2 = SimWorld(WorldConfig.from_yaml(camera=CameraModel(W, H), scenario="sweep", seed=2, texture_size=512,
                                        tissue_seed=3, tissue_detail=0.12))
    try:
        a = w2.render()
        assert lens.apply(a, 0.0) is a                  # before the splatter
        qd = np.array([0.03, 0.0, -0.03, 0.0, 0.04, 0.0, 0.0])
        for _ in range(40):
            w2.step(0.025, qd)                         # the camera moves and the tool goes on
        b = w2.render()
    finally:
        w2.close()
    ca, cb = lens.apply(a, 1.0).astype(float), lens.apply(b, 1.0).astype(float)
    alpha = lens.coverage_map(1.0)
    core, clear = alpha > 0.85, alpha < 0.01
    assert core.mean() > 0.1
    scene_change = np.abs(a.astype(float) - b.astype(float)).mean(axis=2)
    blob_change = np.abs(ca - cb).mean(axis=2)
    print(f"\nmean change: scene {scene_change[clear].mean():.1f}, under the blob {blob_change[core].mean():.1f}")
    assert scene_change[clear].mean() > 15.0
    assert blob_change[core].mean() < 0.25 * scene_change[clear].mean()
    # Reddish blob; wiped by cleaning.
    assert ca[core][:, 0].mean() > 1.5 * ca[core][:, 1].mean()
    assert lens.clean(2.0) == 1 and not lens.any_active(2.5)
    assert lens.apply(b, 2.5) is b


def test_press_and_pull_deform_the_tissue_around_the_tip(world):
    from sim.procedures import Interaction, apply_deformation as _apply_deformation

    img, _, mask = world.render_with_labels()
    tr = world.truth()
    T = world.camera_pose_matrix()
    tip = tr.tool_tip_world
    c = np.array([tip[0], tip[1], world.tissue.height(tip[0], tip[1])])
    uv = world.camera.project(T[:3, :3].T @ (c - T[:3, 3]))
    v, u = np.mgrid[0:H, 0:W]
    r = np.hypot(u - uv[0], v - uv[1])
    for ia in (Interaction("press", "press", 0.004, c, np.array([0, 0, -1.0])),
               Interaction("pull", "pull", 0.01, c, np.array([0.0, -0.6, 0.8]))):
        out = _apply_deformation(img, mask, ia, T, world.camera)
        d = np.abs(out.astype(float) - img.astype(float)).mean(axis=2)
        near, far = (r < 25) & ~mask, r > 80
        print(f"\n{ia.kind}: mean change near the tip {d[near].mean():.1f}, far {d[far].mean():.2f}")
        assert d[near].mean() > 4.0 and d[far].mean() < 0.3
        assert np.array_equal(out[mask], img[mask])   # the instrument is not warped
    assert deform_tissue(img, mask, uv, 20.0, 0.0, "press") is img


# --------------------------------------------------------------------------- script, depth events
def test_default_script_has_every_situation(world):

    T0 = world.camera_pose_matrix()
    geom = _Geom(world.anchor, world.tissue.height, world.port, world.port2,
                 T0[:2, 0] / np.linalg.norm(T0[:2, 0]), T0[:2, 1] / np.linalg.norm(T0[:2, 1]))
    for seed in (0, 1, 2):
        sc = build_script(seed, geom, ProcedureConfig())
        kinds = {t.kind for t in sc.tasks}
        assert {"suturing", "dissection", "sweep", "two_instruments", "inspect", "local_shift",
                "contamination"} <= kinds
        assert kinds & {"exchange", "global_transition"}
        assert {p.subtype for p in sc.puffs} == {"mild", "severe"} and len(sc.splatters) >= 1
        assert sc.tasks[-1].t1 == pytest.approx(150.0)
        segs = {s.kind for s in sc.primary.segments}
        assert {"press", "pull", "dissect", "withdraw", "absent", "insert", "move"} <= segs
        assert any(s.kind == "insert" for s in sc.secondary.segments)   # the second instrument comes in
        ts = np.arange(0.0, 150.0, 0.01)
        for path in (sc.primary, sc.secondary):
            P = np.array([path.tip_position(t) for t in ts[::5]])
            v = np.linalg.norm(np.diff(P, axis=0), axis=1) / 0.05
            assert v.max() < 1.0                                         # continuous tip paths
            inside = np.array([path.present(t) and path.phase(t) not in ("withdraw", "insert") for t in ts[::5]])
            hover = P[:, 2] - world.tissue.height(P[:, 0], P[:, 1])
            assert hover[inside].min() >= PRESS_HOVER - 1e-9
        assert sc.primary.present(0.0) and not all(sc.primary.present(t) for t in ts[::50])
    again = build_script(1, geom, ProcedureConfig())
    assert [t.to_dict() for t in again.tasks] == [t.to_dict() for t in build_script(1, geom, ProcedureConfig()).tasks]


def test_depth_events_from_a_trace():
    t = np.arange(0.0, 20.0, 1 / 15)
    z = np.full_like(t, 0.08)
    z[(t > 3) & (t <= 6)] = 0.08 - 0.01 * (t[(t > 3) & (t <= 6)] - 3)
    z[t > 6] = 0.05
    z[t > 12] = 0.05 + 0.015 * np.minimum(t[t > 12] - 12, 2.0)
    ev = depth_events(t, z + 0.0003 * np.sin(7 * t))
    assert [e["subtype"] for e in ev] == ["advance", "retreat"]
    assert ev[0]["t_s"] == pytest.approx(3.0, abs=0.4) and ev[0]["t_e"] == pytest.approx(6.0, abs=0.4)
    assert ev[0]["dz_mm"] == pytest.approx(-30.0, abs=3.0)


# --------------------------------------------------------------------------- expert
def _ob(t, uv=(80.0, 60.0), **kw):
    base = dict(t=t, uv1=None if uv is None else np.array(uv, float), present1=True, uv2=None, present2=False,
                z=0.075, lam=0.55, roll_deg=0.0, smoke=0.0, contaminated=False, task="dissection", distance="mid")
    base.update(kw)
    return Observation(**base)


def _run(op, obs_fn, t_end, lam=0.55):
    out = []
    for k in range(int(t_end * 10)):
        t = k / 10
        out.append(op.update(t, obs_fn(t), lam))
    return out


def test_expert_strategy_choices():
    p = ExpertParams(latency_s=0.3, overshoot_prob=0.0, z_mid_mm=75.0)
    # Tool far to the right and moving: horizontal tracking toward it (+du: view moves right).
    op = ExpertOperator(p, W, H, 0.38)
    cmds = _run(op, lambda t: _ob(t, (80 + 55 + 10 * t, 62)), 1.5)
    assert cmds[-1].strategy == "horizontal_tracking" and (cmds[-1].du, cmds[-1].dv, cmds[-1].dz) == (1, 0, 0)
    # Centred and still: stable hold; too far from the tissue for a close task: depth approach.
    op = ExpertOperator(p, W, H, 0.38)
    assert _run(op, lambda t: _ob(t), 1.0)[-1].strategy == "stable_hold"
    c = _run(op, lambda t: _ob(t, distance="close"), 1.0)[-1]
    assert (c.strategy, c.dz) == ("depth_approach", 1)
    # Smoke: a mild retreat (dz = -1), then hold while it lasts.
    op = ExpertOperator(p, W, H, 0.38)
    cmds = _run(op, lambda t: _ob(t, smoke=0.5 if t > 0.5 else 0.0), 2.5)
    names = [c.strategy for c in cmds]
    assert "visibility_mild_retreat" in names
    assert all(c.dz == -1 for c in cmds if c.strategy == "visibility_mild_retreat")
    # Lens contamination: withdraw to the cleaning depth, wait, re-insert.
    op = ExpertOperator(p, W, H, 0.38, lambda_max=0.95)
    lam = [0.55]
    seq = []
    cleaned = False
    for k in range(200):
        t = k / 10
        c = op.update(t, _ob(t, contaminated=t > 0.5 and not cleaned, lam=lam[0]), lam[0])
        if op.request_clean:
            op.request_clean, cleaned = False, True
        lam[0] = float(np.clip(lam[0] - 0.02 * c.dz, 0.2, 0.95))
        seq.append(c.phase if c.strategy == "contamination_withdrawal" else c.strategy)
    assert "withdraw" in seq and "clean" in seq and "reinsert" in seq
    assert seq.index("withdraw") < seq.index("clean") < seq.index("reinsert")
    assert lam[0] == pytest.approx(0.55, abs=0.03)


@pytest.mark.timeout(60)
def test_expert_law_keeps_depth_during_lateral_motion():
    """The product law the expert runs holds the depth: lateral commands must not slide the scope in."""
    from lapcam_nodes.core.params import config
    from lapcam_nodes.description import RobotConfig
    from sim.expert import expert_controller

    robot = config(RobotConfig, "robot.yaml")
    w = SimWorld(WorldConfig.from_yaml(camera=CameraModel(W, H), scenario="dwell", texture_size=512, tissue_seed=3))
    try:
        ctl = expert_controller(w.camera, dataclasses.asdict(robot), s_u=15.0, s_v=15.0)
        lam0, uv0 = w.truth().lambda_ratio, w.truth().tip_uv
        for i in range(150):
            t = i * 0.01
            ctl.set_joint_state(t, robot.joint_names, w.q)
            ctl.set_image(t, W, H)
            ctl.set_tool(t, False, math.nan, math.nan, 0.0)
            ctl.set_direction(t, 1, 0, 0, "expert", ttl=0.25)
            out = ctl.step(t)
            assert out.source == "expert"
            w.step(0.01, out.qdot)
        tr = w.truth()
    finally:
        w.close()
    assert tr.tip_uv[0] < uv0[0] - 10          # the view moved right: the tool moved left in the image
    assert abs(tr.lambda_ratio - lam0) * 380 < 2.0 and tr.rcm_error_mm < 1.0


def test_cdr_encoders_match_rclpy():
    """The bag's messages are encoded here (zeroed padding: byte-identical bags per seed)."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, Image, JointState

    from lapcam_nodes.image_codec import camera_info, rgb_to_image
    from lapcam_nodes.bag.cdr import cdr_camera_info, cdr_image_rgb8, cdr_joint_state

    t_ns, stamp = 12_340_000_001, Time(sec=12, nanosec=340_000_001)
    names = [f"joint{i}" for i in range(1, 8)]
    js = deserialize_message(cdr_joint_state(t_ns, names, np.arange(7) * 0.1, -np.arange(7) * 0.01), JointState)
    ref = JointState()
    ref.header.stamp, ref.name = stamp, names
    ref.position, ref.velocity = list(np.arange(7) * 0.1), list(-np.arange(7) * 0.01)
    assert js == ref
    rgb = (np.random.default_rng(0).random((12, 16, 3)) * 255).astype(np.uint8)
    assert deserialize_message(cdr_image_rgb8(t_ns, "camera_optical", rgb), Image) == \
        rgb_to_image(rgb, stamp, "camera_optical")
    K = CameraModel(320, 240).K
    assert deserialize_message(cdr_camera_info(t_ns, "camera_optical", K, 320, 240), CameraInfo) == \
        camera_info(K, 320, 240, stamp, "camera_optical")


def test_expert_gives_up_blocked_motions():
    """A withdrawal the joint limits stop: clean from there, do not wait for ever."""
    p = ExpertParams(latency_s=0.3, contamination_delay_s=0.5, clean_s=2.0, overshoot_prob=0.0)
    op = ExpertOperator(p, W, H, 0.38, lambda_max=0.9)
    lam, cleaned, seq = 0.55, False, []
    for k in range(120):
        t = k / 10
        c = op.update(t, _ob(t, contaminated=t > 0.5 and not cleaned, lam=lam), lam)
        if op.request_clean:
            op.request_clean, cleaned = False, True
        lam = float(min(lam - 0.02 * c.dz, 0.62))          # blocked at 0.62 on the way out
        seq.append(c.phase if c.strategy == "contamination_withdrawal" else c.strategy)
    assert "clean" in seq and "reinsert" in seq and cleaned
    assert [w for _, w in op.stalls] == ["withdraw"]
    assert seq[-1] == "stable_hold"
    # A depth approach that makes no progress (no-go plane) is given up too.
    op = ExpertOperator(p, W, H, 0.38)
    cmds = _run(op, lambda t: _ob(t, distance="close", z=0.075), 4.0)
    assert cmds[5].strategy == "depth_approach" and cmds[-1].strategy != "depth_approach"
    assert [w for _, w in op.stalls] == ["depth_approach"]


@pytest.mark.timeout(60)
def test_generate_procedures_summary_writes_the_cost_table(tmp_path):
    """generate_procedures.py --summary: per set, the CPU and wall seconds each worker recorded
    in index.json, CPU per simulated second, bag size and event counts (docs/procedures/cost.md)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    d = tmp_path / "tune"
    procs = {}
    for seed, cpu, wall in ((0, 150.0, 200.0), (1, 250.0, 400.0)):
        (d / f"proc_{seed:04d}").mkdir(parents=True)
        (d / f"proc_{seed:04d}" / f"proc_{seed:04d}_0.mcap").write_bytes(b"x" * 2_000_000)
        procs[str(seed)] = {"bag": f"proc_{seed:04d}", "cpu_s": cpu, "wall_s": wall, "frames": 2250, "seed": seed,
                            "events": {"depth": 10 + seed, "interaction": 20}, "primary_in_view": 0.98}
    procs["2"] = {"seed": 2, "error": "RuntimeError('boom')"}        # a failed one is left out
    (d / "index.json").write_text(json.dumps({"config": {"duration": 100.0, "fps": 15.0, "width": 320, "height": 240},
                                              "procedures": procs}))
    out = tmp_path / "cost.md"
    r = subprocess.run([sys.executable, str(root / "scripts/generate_procedures.py"), "--summary", str(d),
                        "--summary-out", str(out)], capture_output=True, text=True, timeout=50)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert text.startswith("<!-- written by scripts/generate_procedures.py --summary -->")
    assert ("| tune | 0, 1 | 100 s, 320x240, 15 | 150 / 200 / 250 | 2.00 | 200 / 400 | 2 | "
            "depth 10.5, interaction 20.0 | 0.980 |") in text, text
