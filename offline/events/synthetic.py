"""Small synthetic laparoscopic sequences with known event intervals (tests, tuning aid).

Not the simulator: a flat procedural tissue texture seen by a pinhole camera that
can pan and move along its axis (a zoom of the texture), a dark instrument shaft
entering from the image border, local tissue deformation around the tip during
interactions (a smooth oscillating displacement field), smoke (blend toward a light
haze with a little blur) and a lens blob fixed on the image (opaque reddish disc).

``SynthSpec`` lists the events; ``render(spec)`` yields (t, rgb) frames;
``write_bag(path, spec)`` records them as a rosbag2 MCAP bag (``/camera/image_raw``
rgb8, ``/camera/camera_info``, ``/joint_states``) with a ``truth.json`` sidecar in
the format of the simulated procedures.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

__all__ = ["SynthEvent", "SynthSpec", "render", "write_bag"]


def _min_jerk(s: np.ndarray | float) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass
class SynthEvent:
    type: str            # interaction | depth | visibility | contamination | idle_tool | pan
    t_s: float
    t_e: float
    amount: float = 0.0  # depth: relative change (-0.25 = advance by 25 %); pan: px/s; smoke: alpha
    subtype: str = ""


@dataclass
class SynthSpec:
    duration: float = 12.0
    fps: float = 30.0
    size: tuple[int, int] = (320, 240)
    seed: int = 0
    events: list[SynthEvent] = field(default_factory=list)
    z0: float = 0.08     # m, working distance at the start (truth.json only)


def _texture(size: int, rng: np.random.Generator) -> np.ndarray:
    acc = np.zeros((size, size), np.float32)
    for cells, w in ((8, 1.0), (24, 0.6), (64, 0.45), (160, 0.35), (400, 0.25)):
        n = rng.standard_normal((cells, cells)).astype(np.float32)
        acc += w * cv2.resize(n, (size, size), interpolation=cv2.INTER_CUBIC)
    acc = (acc - acc.mean()) / (acc.std() + 1e-6)
    tex = np.empty((size, size, 3), np.float32)
    tex[..., 0] = 170 + 45 * acc
    tex[..., 1] = 85 + 35 * acc
    tex[..., 2] = 75 + 30 * acc
    # a few vessels
    for _ in range(40):
        p = rng.uniform(0, size, 2)
        pts = [p.copy()]
        ang = rng.uniform(0, 2 * np.pi)
        for _k in range(30):
            ang += rng.normal(0, 0.3)
            p = p + 12 * np.array([math.cos(ang), math.sin(ang)])
            pts.append(p.copy())
        cv2.polylines(tex, [np.round(np.array(pts)).astype(np.int32)], False,
                      (120.0, 30.0, 60.0), thickness=int(rng.integers(1, 4)), lineType=cv2.LINE_AA)
    return np.clip(tex, 0, 255)


class _Scene:
    def __init__(self, spec: SynthSpec) -> None:
        self.spec = spec
        rng = np.random.default_rng(spec.seed)
        self.rng = rng
        self.tex = _texture(1400, rng)
        self.W, self.H = spec.size
        self.entry = np.array([0.05 * self.W, 1.05 * self.H])
        self.home = np.array([0.45 * self.W, 0.5 * self.H])
        self.blob_c = (int(0.72 * self.W), int(0.35 * self.H))
        self.blob_r = int(0.26 * min(self.W, self.H))

    def z(self, t: float) -> float:
        z = 1.0
        for e in self.spec.events:
            if e.type == "depth":
                z *= 1.0 + e.amount * float(_min_jerk((t - e.t_s) / (e.t_e - e.t_s)))
        return z

    def pan(self, t: float) -> np.ndarray:
        off = np.zeros(2)
        for e in self.spec.events:
            if e.type == "pan":
                s = float(np.clip((t - e.t_s) / (e.t_e - e.t_s), 0, 1))
                off += np.array([e.amount * (e.t_e - e.t_s) * s, 0.0])
        return off

    def active(self, kind: str, t: float) -> SynthEvent | None:
        for e in self.spec.events:
            if e.type == kind and e.t_s <= t <= e.t_e:
                return e
        return None

    def tip(self, t: float) -> np.ndarray:
        base = self.home + np.array([25 * math.sin(0.21 * t), 15 * math.sin(0.13 * t)])
        for kind, amp, f in (("interaction", 9.0, 1.3), ("idle_tool", 40.0, 0.7)):
            e = self.active(kind, t)
            if e is not None:
                s = t - e.t_s
                base = base + amp * np.array([math.sin(2 * math.pi * f * s), 0.6 * math.sin(2 * math.pi * f * s * 0.7)])
        return base

    def frame(self, t: float) -> np.ndarray:
        W, H = self.W, self.H
        m = 1.0 / self.z(t)                    # magnification
        c = np.array([700.0, 700.0]) + self.pan(t)
        s = 1.6 / m                            # canvas px per view px
        A = np.array([[s, 0, c[0] - s * W / 2], [0, s, c[1] - s * H / 2]], np.float32)
        view = cv2.warpAffine(self.tex, A, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT)
        tip = self.tip(t)
        e = self.active("interaction", t)
        if e is not None:
            # local tissue deformation: smooth displacement field pulled by the tool
            yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
            sig = 0.07 * W
            g = np.exp(-((xx - tip[0]) ** 2 + (yy - tip[1]) ** 2) / (2 * sig * sig))
            ph = 2 * math.pi * 2.0 * (t - e.t_s)
            amp = 6.0 * math.sin(ph)
            mx = (xx - amp * g).astype(np.float32)
            my = (yy - 0.7 * amp * g * math.cos(ph)).astype(np.float32)
            view = cv2.remap(view, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        # shading (endoscope light)
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - W / 2) / W) ** 2 + ((yy - H / 2) / H) ** 2
        view = view * (1.0 - 0.5 * r2)[..., None]
        # instrument shaft
        d = tip - self.entry
        nrm = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
        w0, w1 = 0.06 * W, 0.035 * W
        poly = np.array([self.entry + nrm * w0, tip + nrm * w1, tip - nrm * w1, self.entry - nrm * w0])
        cv2.fillPoly(view, [np.round(poly * 16).astype(np.int32)], (55.0, 57.0, 62.0),
                     lineType=cv2.LINE_AA, shift=4)
        jaw = tip + d / (np.linalg.norm(d) + 1e-9) * 0.03 * W
        cv2.line(view, tuple(np.round(tip).astype(int)), tuple(np.round(jaw).astype(int)),
                 (150.0, 150.0, 155.0), 3, cv2.LINE_AA)
        e = self.active("visibility", t)
        if e is not None:
            ramp = 0.25
            a = (e.amount or 0.6) * min(1.0, (t - e.t_s) / ramp, (e.t_e - t) / ramp + 1e-9)
            a = max(0.0, a)
            haze = np.array([225.0, 220.0, 220.0], np.float32)
            view = cv2.GaussianBlur(view, (0, 0), 0.5 + 2.0 * a) * (1 - a) + haze * a
        e = self.active("contamination", t)
        if e is not None:
            blob = np.zeros((H, W), np.float32)
            cv2.circle(blob, self.blob_c, self.blob_r, 1.0, -1, cv2.LINE_AA)
            blob = cv2.GaussianBlur(blob, (0, 0), 4.0)[..., None]
            view = view * (1 - blob) + np.array([150.0, 40.0, 35.0], np.float32) * blob
        noise = self.rng.normal(0, 1.5, view.shape).astype(np.float32)
        return np.clip(view + noise, 0, 255).astype(np.uint8)


def render(spec: SynthSpec) -> Iterator[tuple[float, np.ndarray]]:
    sc = _Scene(spec)
    n = int(round(spec.duration * spec.fps))
    for i in range(n):
        t = i / spec.fps
        yield t, sc.frame(t)


def truth(spec: SynthSpec) -> dict:
    sc = _Scene(spec)
    ts = np.arange(0, spec.duration, 1.0 / spec.fps)
    evs = [{"type": e.type, "subtype": e.subtype or e.type, "t_s": e.t_s, "t_e": e.t_e}
           for e in spec.events if e.type in ("interaction", "depth", "visibility", "contamination")]
    return {"seed": spec.seed, "duration": spec.duration, "fps": spec.fps,
            "resolution": list(spec.size), "events": evs, "strategies": [],
            "depth": {"t": [float(x) for x in ts], "z": [float(spec.z0 * sc.z(x)) for x in ts]}}


def write_bag(path: str | Path, spec: SynthSpec, t0_s: float = 100.0, with_truth: bool = True,
              chunk_size: int = 1 << 20) -> Path:
    """Record the sequence as a bag folder; returns its path."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from lapcam_nodes.image_codec import camera_info, rgb_to_image
    from lapcam_nodes.bag import BagWriter

    path = Path(path)
    W, H = spec.size
    f = (H / 2) / math.tan(math.radians(30))
    K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]])
    with BagWriter(path, chunk_size=chunk_size, flush_interval_s=None) as w:
        w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image")
        w.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo")
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i, (t, rgb) in enumerate(render(spec)):
            ns = int(round((t0_s + t) * 1e9))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            w.write("/camera/image_raw", serialize_message(rgb_to_image(rgb, stamp, "camera_optical")), ns)
            w.write("/camera/camera_info", serialize_message(camera_info(K, W, H, stamp, "camera_optical")), ns)
            # the arm holds still (home pose): the synthetic "camera motion" is image-space only
            js = JointState(name=[f"joint{k}" for k in range(1, 8)],
                            position=[0.3956, 0.025, -0.4075, 1.4098, 0.014, 1.3283, 0.0])
            js.header.stamp = stamp
            w.write("/joint_states", serialize_message(js), ns)
    if with_truth:
        (path / "truth.json").write_text(json.dumps(truth(spec)))
    return path
