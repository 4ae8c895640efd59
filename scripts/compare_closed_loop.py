#!/usr/bin/env python3
"""Closed-loop comparison on held-out simulated procedures: the full system (direction
predictor + IBVS-RCM controller), the reactive IBVS baseline, and a human camera-assistant
model (sim/assistant_model.py), on the same scenarios (same seed: same anatomy, instrument
paths, smoke), with the paper's metrics (offline/metrics.py).

    python scripts/compare_closed_loop.py --model lapcam_nodes/models/direction_cnn.pt \
        --seeds 100,101 --duration 90          # writes benchmarks/closed_loop_compare.txt + .json + figure

Arms (all through the product's ControllerCore and QP safety filter, 100 Hz, camera 15 fps):
  full      mode predictor; the predictor runs at 10 Hz on the rendered frame (smoke and tissue
            deformation included), the classical tool tracker gives the feature
  reactive  mode baseline: centre the tracked tool tip, hold the depth
  human     the assistant model: the expert's decisions with human delay, overshoot, fatigue;
            its hand tremor and sway added to the joint velocities (keeping the trocar point)
  expert    (--expert) the privileged expert that made the training data, for reference
Scenarios: the procedure generator's scripts for held-out seeds (never trained or tuned on),
with a fixed task list without lens contamination (the cleaning sequence is not in this
in-process loop; see docs/predictor.md).
Metrics: e_cen (px, tip to principal point, frames with the tip in view), image shaking S
(KLT, px/frame), time to target (after each task start: error < 10 % of the width for 0.5 s),
e_depth on the working distance against the task's preferred distance (mm and relative),
R (>= 4 Hz, printed and mean-removed), pose jitter J (RMS, 2 Hz Butterworth), tip in view.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TASKS = ("sweep", "dissection", "local_shift", "suturing", "global_transition", "inspect", "two_instruments",
         "exchange", "sweep")
ARMS = ("full", "reactive", "human")


def run_arm(seed: int, arm: str, duration: float, model_path: str, width: int = 320, height: int = 240,
            fps: float = 15.0, control_hz: float = 100.0, quantize: str = "none") -> dict:
    """One arm on one scenario; per-frame truth arrays + the metrics."""
    import cv2
    import yaml

    from lapcam_nodes.core.camera import CameraModel
    from lapcam_nodes.core.controller import ControllerCore
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams
    from sim.expert import ExpertLaw, ExpertOperator, ExpertParams, Observation, controller_params_from_yaml, \
        horizon_roll
    from sim.effects import LensContamination, SmokeEffect
    from sim.procedures import ProcedureConfig, build_script
    from sim.procedures import ScriptGeometry as _Geom, apply_deformation as _apply_deformation
    from sim.world import REPO_ROOT, SimWorld, WorldConfig

    import torch
    torch.set_num_threads(1)
    cfg = ProcedureConfig(duration=duration, width=width, height=height, fps=fps, tasks=TASKS, write_images=False)
    robot = yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())["/**"]["ros__parameters"]
    cam = CameraModel.from_params(yaml.safe_load((REPO_ROOT / "config" / "camera.yaml").read_text())) \
        .scaled(width, height)
    world = SimWorld(WorldConfig.from_yaml(camera=cam, scenario="dwell", seed=int(seed),
                                           tissue_seed=1000 + int(seed) % 997, second_instrument=True,
                                           tissue_detail=cfg.tissue_detail, texture_size=int(cfg.texture_size)))
    wall0 = time.perf_counter()
    try:
        T0 = world.camera_pose_matrix()
        ex = T0[:2, 0] / np.linalg.norm(T0[:2, 0])
        ey = T0[:2, 1] / np.linalg.norm(T0[:2, 1])
        geom = _Geom(world.anchor.copy(), world.tissue.height, world.port.copy(), world.port2.copy(), ex, ey)
        script = build_script(int(seed), geom, cfg)
        world.set_tool_path(script.primary)
        world.set_second_tool_path(script.secondary)
        smoke = SmokeEffect(script.puffs, width, height)
        lens = LensContamination(script.splatters, width, height)
        ep = ExpertParams.sample(int(seed))
        s_u = ep.step_frac * width
        mode = "baseline" if arm == "reactive" else "predictor"
        params = controller_params_from_yaml(mode=mode, rate_hz=control_hz, s_u=s_u, s_v=s_u, s_z_mm=ep.s_z_mm)
        kin = ScopeKinematics(str(REPO_ROOT / robot["urdf_path"]), robot["joint_names"])
        ctl = ControllerCore(params, kin, cam.K, (width, height), np.array(robot["trocar_xyz"]),
                             robot["scope_length"], robot["lambda_initial"])
        hand_kin = ScopeKinematics(str(REPO_ROOT / robot["urdf_path"]), robot["joint_names"])
        tracker = ToolTipTracker(TrackerParams())
        operator, predictor, human = None, None, None
        lateral = float(params.gains.k_f[0]) * s_u
        if arm == "expert":
            operator = ExpertOperator(ep, width, height, robot["scope_length"], lateral_speed_px=lateral,
                                      lambda_max=float(params.limits.lam_max))
            law = ExpertLaw(params.gains, robot["lambda_initial"], k_lambda=ep.k_lambda)
            ctl.law = law
        elif arm == "human":
            from sim.assistant_model import AssistantParams, HumanAssistant

            human = HumanAssistant(ep, AssistantParams(seed=int(seed)), width, height, robot["scope_length"],
                                   lateral, float(params.limits.lam_max))
            operator = human
        elif arm == "full":
            from lapcam_nodes.core.predictor import Predictor, PredictorSettings

            predictor = Predictor(PredictorSettings(model_path=model_path, quantize=quantize), root=ROOT)
            if predictor.error:
                raise RuntimeError(predictor.error)
        names = list(robot["joint_names"])
        roll0 = horizon_roll(T0[:3, :3])
        dt = 1.0 / control_hz
        decide_every = int(round(control_hz / 10.0))
        next_frame = 0.0
        rgb = None
        rec = {k: [] for k in ("t", "uv", "in", "cam", "z", "zdes", "lam", "task")}
        grays, lat, strategies = [], [], []
        z_des = {"close": 1e-3 * ep.z_close_mm, "mid": 1e-3 * ep.z_mid_mm, "wide": 1e-3 * ep.z_wide_mm}
        for i in range(int(round(duration * control_hz))):
            t = i * dt
            q = world.q
            ctl.set_joint_state(t, names, q)
            frame = t + 1e-9 >= next_frame
            decide = i % decide_every == 0
            if frame or decide:
                tr = world.truth()
                T = world.camera_pose_matrix()
            if frame:
                next_frame += 1.0 / fps
                img, _, mask = world.render_with_labels()
                for path in (script.primary, script.secondary):
                    if path is script.secondary and not tr.second_present:
                        continue
                    ia = path.interaction(t)
                    if ia is not None:
                        img = _apply_deformation(img, mask, ia, T, cam)
                rgb = lens.apply(smoke.apply(img, t), t)
                ctl.set_image(t, width, height)
                if arm in ("full", "reactive"):
                    det = tracker.update(rgb, t)
                    ctl.set_tool(t, det.visible, det.u if det.visible else math.nan,
                                 det.v if det.visible else math.nan, det.confidence)
                else:
                    vis = bool(tr.tip_in_view)
                    ctl.set_tool(t, vis, float(tr.tip_uv[0]) if vis else math.nan,
                                 float(tr.tip_uv[1]) if vis else math.nan, 1.0 if vis else 0.0)
                tk = script.task_at(t)
                rec["t"].append(t)
                rec["uv"].append(tr.tip_uv.tolist())
                rec["in"].append(bool(tr.tip_in_view))
                rec["cam"].append(T[:3, 3].tolist())
                rec["z"].append(world.working_distance())
                rec["zdes"].append(z_des[tk.distance])
                rec["lam"].append(tr.lambda_ratio)
                rec["task"].append(tk.t0)
                grays.append(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
            if decide and predictor is not None and rgb is not None:
                p = predictor.predict(rgb)
                lat.append(p.latency_ms)
                strategies.append(p.strategy_name)
                ctl.set_direction(t, p.du, p.dv, p.dz, "predictor", ttl=0.3, strategy=p.strategy_name)
            elif decide and operator is not None:
                tk = script.task_at(t)
                site = np.array([tk.site[0], tk.site[1], float(world.tissue.height(*tk.site))])
                pc = T[:3, :3].T @ (site - T[:3, 3])
                roll = math.degrees(math.remainder(horizon_roll(T[:3, :3]) - roll0, 2 * math.pi))
                ob = Observation(
                    t=t, uv1=tr.tip_uv.copy() if tr.tip_in_view else None, present1=tr.tool_present,
                    uv2=tr.second_tip_uv.copy() if tr.second_tip_in_view else None, present2=tr.second_present,
                    z=world.working_distance(), lam=tr.lambda_ratio, roll_deg=roll, smoke=smoke.density(t),
                    contaminated=lens.any_active(t), task=tk.kind, distance=tk.distance,
                    site_uv=cam.project(pc) if pc[2] > 1e-3 else None, two_tools=tk.two_tools)
                cmd = operator.update(t, ob, tr.lambda_ratio)
                if arm == "expert":
                    law.droll = cmd.droll
                    ctl.set_direction(t, cmd.du, cmd.dv, cmd.dz, "expert", ttl=0.25, strategy=cmd.strategy)
                else:
                    ctl.set_direction(t, cmd.du, cmd.dv, cmd.dz, "teleop", ttl=0.25, strategy=cmd.strategy,
                                      droll=cmd.droll)
            out = ctl.step(t)
            qdot = out.qdot
            if human is not None:
                qdot = qdot + human.hand_qdot(t, hand_kin, q, float(tr.lambda_ratio))
            world.step(dt, qdot)
    finally:
        world.close()
    res = {k: np.asarray(v) for k, v in rec.items()}
    m = metrics(res, grays, cam, width, robot["scope_length"])
    m.update(seed=seed, arm=arm, wall_s=round(time.perf_counter() - wall0, 1), frames=len(grays))
    if lat:
        m["predictor_latency_ms_p50"] = float(np.percentile(lat, 50))
        m["predictor_latency_ms_p99"] = float(np.percentile(lat, 99))
    m["trace"] = {"t": res["t"][::3].round(3).tolist(), "err": _err(res, cam)[::3].round(1).tolist(),
                  "z": res["z"][::3].round(4).tolist(), "zdes": res["zdes"][::3].round(4).tolist()}
    return m


def _err(res: dict, cam) -> np.ndarray:
    c = np.array([cam.K[0, 2], cam.K[1, 2]])
    e = np.linalg.norm(res["uv"] - c, axis=1)
    return np.where(res["in"], e, np.nan)


def metrics(res: dict, grays: list, cam, width: int, scope_length: float) -> dict:
    from offline import metrics as M

    c = np.array([cam.K[0, 2], cam.K[1, 2]])
    uv = np.where(res["in"][:, None], res["uv"], np.nan)
    e_cen = M.centering_error(uv, np.tile(c, (len(uv), 1)))
    S = M.image_shaking(grays).S
    err = _err(res, cam)
    ttt = []
    starts = np.unique(res["task"])
    for k, t0 in enumerate(starts[1:], 1):          # each new task (the first starts centred)
        sel = (res["t"] >= t0) & (res["t"] < (starts[k + 1] if k + 1 < len(starts) else np.inf))
        v = M.time_to_target(res["t"][sel], err[sel], threshold_px=0.1 * width, hold_s=0.5)
        ttt.append(float(v))           # from the task start (NaN: never reached)
    ttt = np.array(ttt)
    d = M.depth_error(res["z"], res["zdes"])
    R = M.high_frequency_ratio(res["t"], res["cam"])
    J = M.pose_jitter(res["t"], res["cam"])
    return {"e_cen_px": float(e_cen), "S_px": float(S), "time_to_target_s": float(np.nanmean(ttt)) if
            np.isfinite(ttt).any() else math.nan, "targets_reached": f"{int(np.isfinite(ttt).sum())}/{len(ttt)}",
            "e_depth_mm": 1e3 * float(d.abs), "e_depth_rel": float(d.rel),
            "R_paper": float(np.mean(R.paper)), "R_mean_removed": float(np.nanmean(R.mean_removed)),
            "J_m_s": float(J.J), "tip_in_view": float(M.fraction_in_view(res["in"]))}


KEYS = [("e_cen_px", "e_cen (px)", "{:.1f}"), ("S_px", "S (px/frame)", "{:.3f}"),
        ("time_to_target_s", "time to target (s)", "{:.2f}"), ("targets_reached", "targets reached", "{}"),
        ("e_depth_mm", "e_depth (mm)", "{:.1f}"), ("e_depth_rel", "e_depth relative", "{:.3f}"),
        ("R_paper", "R (printed, mean axis)", "{:.2e}"), ("R_mean_removed", "R (mean removed)", "{:.3f}"),
        ("J_m_s", "J (m/s, RMS)", "{:.2e}"), ("tip_in_view", "tip in view", "{:.3f}")]


def summarise(runs: list[dict], arms: list[str]) -> dict:
    out = {}
    for a in arms:
        rs = [r for r in runs if r["arm"] == a]
        out[a] = {}
        for k, _, _ in KEYS:
            if k == "targets_reached":
                n = [tuple(map(int, r[k].split("/"))) for r in rs]
                out[a][k] = f"{sum(x for x, _ in n)}/{sum(y for _, y in n)}"
            else:
                out[a][k] = float(np.nanmean([r[k] for r in rs]))
    return out


def rel(a: float, b: float) -> str:
    return f"{100 * (a - b) / b:+.1f} %" if b and b == b and a == a else "  -  "


def report(runs: list[dict], summary: dict, args) -> str:
    arms = list(summary)
    L = [f"# Closed loop on held-out simulated procedures: seeds {args.seeds}, {args.duration:.0f} s each, "
         f"{args.width}x{args.height} at 15 fps, control 100 Hz",
         f"# written by scripts/compare_closed_loop.py on {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC; "
         f"model {args.model} (quantize {args.quantize})",
         f"# tasks {', '.join(TASKS)} (cut at the duration); paper margins vs human: e_cen -35.26 %, S -62.33 %", "",
         f"  {'metric':<26s}" + "".join(f"{a:>14s}" for a in arms) + "   full vs human   full vs reactive"]
    for k, name, f in KEYS:
        row = f"  {name:<26s}" + "".join(f"{f.format(summary[a][k]):>14s}" for a in arms)
        if k != "targets_reached" and "full" in summary:
            row += f"   {rel(summary['full'][k], summary.get('human', {}).get(k, math.nan)):>13s}" \
                   f"   {rel(summary['full'][k], summary.get('reactive', {}).get(k, math.nan)):>15s}"
        L.append(row)
    L += ["", "Per run:"]
    for r in runs:
        L.append(f"  seed {r['seed']} {r['arm']:<9s} " + ", ".join(f"{n.split(' (')[0]} {f.format(r[k])}"
                                                            for k, n, f in KEYS) + f"  [{r['wall_s']} s wall]"
                 + (f"  predictor p50/p99 {r['predictor_latency_ms_p50']:.1f}/{r['predictor_latency_ms_p99']:.1f} ms"
                    if "predictor_latency_ms_p50" in r else ""))
    return "\n".join(L) + "\n"


def figure(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = sorted({r["seed"] for r in runs})
    fig, ax = plt.subplots(2, len(seeds), figsize=(6.5 * len(seeds), 6), squeeze=False)
    for j, s in enumerate(seeds):
        for r in (r for r in runs if r["seed"] == s):
            tr = r["trace"]
            ax[0, j].plot(tr["t"], tr["err"], lw=0.8, label=r["arm"])
            ax[1, j].plot(tr["t"], 1e3 * np.asarray(tr["z"]), lw=0.8, label=r["arm"])
        ax[1, j].plot(tr["t"], 1e3 * np.asarray(tr["zdes"]), "k:", lw=1, label="task distance")
        ax[0, j].set_title(f"seed {s}: tip to image centre (px)")
        ax[1, j].set_title("working distance (mm)")
        ax[1, j].set_xlabel("t (s)")
        ax[0, j].legend(fontsize=7)
        ax[1, j].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="lapcam_nodes/models/direction_cnn.pt")
    ap.add_argument("--quantize", default="none")
    ap.add_argument("--seeds", default="100,101")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--expert", action="store_true", help="also run the privileged expert (reference)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "closed_loop_compare.txt")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "predictor" / "closed_loop.png")
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(",")]
    arms = list(ARMS) + (["expert"] if a.expert else [])
    jobs = [(s, arm) for s in seeds for arm in arms]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as pool:
            runs = list(pool.map(_job, [(s, arm, a) for s, arm in jobs]))
    else:
        runs = [_job((s, arm, a)) for s, arm in jobs]
    summary = summarise(runs, arms)
    text = report(runs, summary, a)
    print(text)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    a.out.with_suffix(".json").write_text(json.dumps({"summary": summary, "runs": [{k: v for k, v in r.items()
                                                                                  if k != "trace"} for r in runs]},
                                                     indent=1))
    figure(runs, a.figure)
    return 0


def _job(x) -> dict:
    s, arm, a = x
    r = run_arm(s, arm, a.duration, a.model, a.width, a.height, quantize=a.quantize)
    print(f"seed {s} {arm}: e_cen {r['e_cen_px']:.1f} px, S {r['S_px']:.3f}, in view {r['tip_in_view']:.3f} "
          f"({r['wall_s']} s)", flush=True)
    return r


if __name__ == "__main__":
    raise SystemExit(main())
