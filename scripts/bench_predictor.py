#!/usr/bin/env python3
"""Direction predictor on the held-out test procedures: both backbones (fp32 and int8) against
the majority-class and reactive-rule baselines, CPU latency in-process, and latency measured
inside the running direction_predictor node (with the controller's loop period and compute
beside it, with and without the predictor running).

    python scripts/bench_predictor.py --dataset /tmp/lapcam_procedures/mined/dataset \
        --model cnn=/tmp/pred_runs/cnn/model.pt --model qwen=/tmp/pred_runs/qwen/model.pt
    # writes benchmarks/predictor.txt (+ .json); --no-dds skips the node runs

Baselines: *majority* answers each axis with the train split's most frequent class;
*reactive rule* is the reactive IBVS baseline as a classifier: the classical tool tracker
(lapcam_nodes.core.tool_tracker) on the frame, du = sign(u - c_x), dv = sign(v - c_y) outside
the knowledge base's deadband (15 px), dz = 0 (the reactive follower never changes depth);
*same rule on the true tip* applies it to the truth sidecar's tip pixel (30 px), when the
sidecars are beside the bags: what a perfect single-frame tool position says about the label.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from lapcam_nodes.core.predictor import AXES, load_model_file
from offline.mining.dataset import SupervisionDataset
from offline.train.data import FrameSet
from offline.train.evaluate import direction_metrics, predict_all

ROOT = Path(__file__).resolve().parents[1]


def full_frames(root: str, split: str) -> tuple[list[dict], np.ndarray]:
    ds = SupervisionDataset(root, split=split)
    return ds.rows, np.stack([np.asarray(ds._array(r["frame_file"])[r["frame_index"]]) for r in ds.rows])


def majority(root: str, rows_test: list[dict]) -> np.ndarray:
    tr = SupervisionDataset(root, split="train").rows
    maj = [int(np.bincount([r[f"d{a}"] + 1 for r in tr], minlength=3).argmax()) for a in AXES]
    return np.tile(maj, (len(rows_test), 1))


def reactive_rule(frames: np.ndarray, deadband_px: float = 15.0) -> np.ndarray:
    from lapcam_nodes.core.tool_tracker import ToolTipTracker, TrackerParams

    out = np.ones((len(frames), 3), int)
    h, w = frames.shape[1:3]
    for i, f in enumerate(frames):
        det = ToolTipTracker(TrackerParams()).update(f, 0.0)   # fresh tracker: single-frame, like the model
        if det.visible:
            for j, (x, c) in enumerate(((det.u, w / 2), (det.v, h / 2))):
                if abs(x - c) > deadband_px:
                    out[i, j] = 2 if x > c else 0
    return out


def oracle_tip_rule(root: str, rows: list[dict], deadband_px: float = 30.0) -> np.ndarray | None:
    """The same rule on the *true* tip pixel (truth sidecars beside the bags named in dataset.json):
    how much a perfect single-frame tool position says about the label. None without sidecars."""
    meta = json.loads((Path(root) / "dataset.json").read_text())
    out = np.ones((len(rows), 3), int)
    cache: dict = {}
    for i, r in enumerate(rows):
        p = Path(meta.get("bags", {}).get(r["procedure"], "")) / "truth.json"
        if not p.is_file():
            return None
        if p not in cache:
            tr = json.loads(p.read_text())
            fr = tr["frames"]
            cache[p] = (np.asarray(fr["t"], float), np.asarray(fr["primary_uv"], float),
                        np.asarray(fr["primary_in_view"], bool), tr["resolution"])
        ft, uv, vis, (w, h) = cache[p]
        k = int(np.argmin(np.abs(ft - (ft[0] + r["t"]))))
        if vis[k]:
            for j, (x, c) in enumerate(((uv[k, 0], w / 2), (uv[k, 1], h / 2))):
                if abs(x - c) > deadband_px:
                    out[i, j] = 2 if x > c else 0
    return out


def latency(model: torch.nn.Module, frame: np.ndarray, n: int = 200) -> tuple[float, float]:
    x = torch.from_numpy(frame).permute(2, 0, 1)[None]
    with torch.inference_mode():
        for _ in range(10):
            model(x)
        t = []
        for _ in range(n):
            t0 = time.perf_counter()
            model(x)
            t.append(1e3 * (time.perf_counter() - t0))
    return float(np.percentile(t, 50)), float(np.percentile(t, 99))


def node_run(model_path: str, frames: np.ndarray, seconds: float, with_predictor: bool, quantize: str) -> dict:
    """Controller (predictor mode, a rig at 100 Hz) with or without the predictor node fed
    30 Hz test frames; the figures both nodes report on /diagnostics at the end."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from lapcam_nodes import topics
    from lapcam_nodes.common import SENSOR_QOS, diagnostic_values
    from lapcam_nodes.image_codec import rgb_to_image
    from lapcam_nodes.launch import NodeProcess, claim_domain_id, ros_env

    env = ros_env(claim_domain_id())
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                             "FASTRTPS_DEFAULT_PROFILES_FILE")})
    logs = Path(tempfile.mkdtemp(prefix="bench_pred_"))
    procs = [NodeProcess.module("lapcam_nodes.ibvs_rcm_controller",
                                ["--params-file", "config/robot.yaml", "--params-file", "config/camera.yaml",
                                 "--params-file", "config/controller.yaml", "-p", "mode:=predictor",
                                 "-p", "joint_state_timeout:=0.5"], env, logs, "controller")]
    if with_predictor:
        procs.append(NodeProcess.module("lapcam_nodes.direction_predictor",
                                        ["--params-file", "config/predictor.yaml", "-p", f"model_path:={model_path}",
                                         "-p", f"quantize:={quantize}"], env, logs, "predictor"))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    rig = Rig(ctx, ex)
    seen: list = []
    rig.node.create_subscription(DiagnosticArray, "/diagnostics", seen.append, 50)
    pub = rig.node.create_publisher(Image, topics.IMAGE, SENSOR_QOS)
    k = {"i": 0}

    def cam():
        f = frames[k["i"] % len(frames)]
        k["i"] += 1
        pub.publish(rgb_to_image(np.ascontiguousarray(f), rig.node.get_clock().now().to_msg(), "camera_optical"))

    rig.node.create_timer(1 / 30, cam)
    try:
        t_end = time.monotonic() + 60.0
        while time.monotonic() < t_end and len(rig.status) < 50:
            ex.spin_once(timeout_sec=0.05)
        seen.clear()
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
        last = lambda name: next((v for v in (diagnostic_values(d, name) for d in reversed(seen)) if v), {})  # noqa
        return {"controller": last("/ibvs_rcm_controller"), "predictor": last("/direction_predictor")}
    finally:
        rig.node.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)
        for p in procs:
            p.stop()


class Rig:
    """Arm driver + camera info + tool tracker as the controller sees them (100 Hz), and the camera."""

    def __init__(self, ctx, ex) -> None:
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo, JointState

        from lapcam_msgs.msg import ControllerStatus, ToolObservation
        from lapcam_nodes import topics
        from lapcam_nodes.common import RELIABLE_QOS, SENSOR_QOS
        from lapcam_nodes.core.params import resolve_path, ros_params

        robot = ros_params(resolve_path("config/robot.yaml"))
        self.q = list(map(float, robot["initial_joint_positions"]))
        self.names = list(robot["joint_names"])
        self.node = Node("bench_rig", context=ctx)
        ex.add_node(self.node)
        self.msgs = (JointState, CameraInfo, ToolObservation)
        self.js = self.node.create_publisher(JointState, topics.JOINT_STATES, SENSOR_QOS)
        self.info = self.node.create_publisher(CameraInfo, topics.CAMERA_INFO, SENSOR_QOS)
        self.tool = self.node.create_publisher(ToolObservation, topics.TOOL_TIP, SENSOR_QOS)
        self.status: list = []
        self.node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, self.status.append, RELIABLE_QOS)
        self.node.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        JointState, CameraInfo, ToolObservation = self.msgs
        stamp = self.node.get_clock().now().to_msg()
        js = JointState(name=self.names, position=self.q)
        js.header.stamp = stamp
        self.js.publish(js)
        info = CameraInfo(width=640, height=480)
        info.header.stamp = stamp
        self.info.publish(info)
        t = ToolObservation(visible=True, u=330.0, v=250.0, confidence=0.9, depth=math.nan)
        t.header.stamp = stamp
        self.tool.publish(t)


def fmt_row(name: str, m: dict) -> str:
    s = m.get("acc_strategy", math.nan)
    return (f"  {name:<34s} " + " ".join(f"{m[f'acc_{a}']:.3f}" for a in AXES) + "   "
            + " ".join(f"{m[f'f1_{a}']:.3f}" for a in AXES) + f"   {m['exact']:.3f}   "
            + (f"{s:.3f}" if s == s else "  -  "))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--model", action="append", default=[], metavar="NAME=PATH")
    ap.add_argument("--split", default="test")
    ap.add_argument("--shipped", default="", help="NAME of the model the node runs (default: the first)")
    ap.add_argument("--seconds", type=float, default=30.0, help="node run length")
    ap.add_argument("--no-dds", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--min-axis-prob", type=float, action="append", default=[],
                    help="also score each fp32 model with this abstention threshold (an axis below it: 0)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "predictor.txt")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    rows, frames = full_frames(a.dataset, a.split)
    truth = np.array([[r["du"] + 1, r["dv"] + 1, r["dz"] + 1] for r in rows])
    res: dict = {"dataset": a.dataset, "split": a.split, "n": len(rows), "models": {}, "baselines": {}}
    res["baselines"]["majority class (train split)"] = direction_metrics(truth, majority(a.dataset, rows))
    res["baselines"]["reactive rule (tool tracker, 15 px)"] = direction_metrics(truth, reactive_rule(frames))
    oracle = oracle_tip_rule(a.dataset, rows)
    if oracle is not None:
        res["baselines"]["same rule on the true tip (30 px)"] = direction_metrics(truth, oracle)
    for spec in a.model:
        name, path = spec.split("=", 1)
        for q in ("none", "int8"):
            model, info = load_model_file(path, quantize=q)
            ev = FrameSet(a.dataset, a.split, tuple(model.cfg.image_size))
            s, d, _ = predict_all(model, ev.images)
            m = direction_metrics(ev.direction.numpy(), d, ev.strategy.numpy(), s, model.cfg.n_strategies)
            m["latency_ms_p50"], m["latency_ms_p99"] = latency(model, frames[0])
            m["parameters"] = int(sum(p.numel() for p in load_model_file(path)[0].parameters()))
            m["file_mb"] = round(Path(path).stat().st_size / 2 ** 20, 2)
            m["command"] = info["meta"].get("command", "")
            res["models"][f"{name} ({'int8' if q == 'int8' else 'fp32'})"] = m
            if q == "none":
                _, _, prob = predict_all(model, ev.images)
                for th in a.min_axis_prob:
                    dd = np.where(prob.max(-1) >= th, prob.argmax(-1), 1)
                    g = direction_metrics(ev.direction.numpy(), dd, ev.strategy.numpy(), s, model.cfg.n_strategies)
                    g.update({k: m[k] for k in ("latency_ms_p50", "latency_ms_p99", "parameters", "file_mb")},
                             command="")
                    res["models"][f"{name} (fp32, min_axis_prob {th})"] = g
    if not a.no_dds and a.model:
        shipped = dict(s.split("=", 1) for s in a.model)[a.shipped or a.model[0].split("=", 1)[0]]
        sample = frames[:: max(1, len(frames) // 300)]
        res["dds"] = {"without predictor": node_run(shipped, sample, a.seconds, False, "none"),
                      "with predictor": node_run(shipped, sample, a.seconds, True, "none"), "model": shipped}
    text = report(res)
    print(text)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    a.out.with_suffix(".json").write_text(json.dumps(res, indent=1, default=str))
    return 0


def report(res: dict) -> str:
    L = [f"# Direction predictor on the {res['split']} split ({res['n']} samples: held-out procedures)",
         f"# written by scripts/bench_predictor.py on {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC",
         f"# dataset {res['dataset']}", "",
         "                                     accuracy u v z   macro-F1 u v z    exact   strategy acc"]
    for k, m in res["baselines"].items():
        L.append(fmt_row(k, m))
    for k, m in res["models"].items():
        L.append(fmt_row(k, m))
    L += ["", "CPU latency in-process (batch 1, 1 thread, 240x320 frame in):  p50 / p99 ms, parameters, file"]
    for k, m in res["models"].items():
        L.append(f"  {k:<34s} {m['latency_ms_p50']:.2f} / {m['latency_ms_p99']:.2f}   {m['parameters']:>9d}   "
                 f"{m['file_mb']} MB")
    if "dds" in res:
        L += ["", f"Inside the running nodes ({res['dds']['model']}; rig at 100 Hz, 30 Hz frames):"]
        for k, v in res["dds"].items():
            if k == "model":
                continue
            c, p = v["controller"], v["predictor"]
            L.append(f"  {k:<20s} controller period p99 {c.get('period_ms_p99', '?')} ms, compute p99 "
                     f"{c.get('compute_ms_p99', '?')} ms, missed {c.get('missed_deadlines', '?')}")
            if p:
                L.append(f"  {'':<20s} predictor {p.get('rate_hz')} Hz, latency p50 {p.get('latency_ms_p50_all')} ms, "
                         f"p99 {p.get('latency_ms_p99_all')} ms over {p.get('predictions')} predictions, "
                         f"dropped frames {p.get('dropped_frames')}, holds {p.get('holds')}")
    L += ["", "Training commands:"] + [f"  {k}: {m['command']}" for k, m in res["models"].items() if "fp32" in k]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
