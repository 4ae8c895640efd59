"""Tool paths: where each instrument's tip is, how its jaws open and how it touches the tissue.

Why analytic segments: every procedure must be a pure function of its seed, and the truth
sidecar needs the exact contact intervals; a path made of timed segments (hold, move,
dissect, press, pull, withdraw, absent, insert) answers both from ``t`` alone, with no state.
A ``ToolPath`` is what ``SimWorld.set_tool_path`` takes (``tip_position``, ``phase``,
``present``, ``jaw_opening_deg``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from sim.effects import smoothstep
from sim.scenario import min_jerk

SurfaceFn = Callable[[Any, Any], Any]

PRESS_HOVER = 0.0005      # m: tip touching the tissue while pressing / grasping
JAW_OPEN, JAW_CLOSED = 32.0, 4.0


@dataclass
class Interaction:
    """Tool-tissue contact at one instant (drives the image-space deformation)."""

    kind: str                 # "press" | "pull"
    subtype: str              # event subtype: "press" | "pull" | "dissect"
    amount: float             # m: press depth, or pull displacement of the grasped tissue
    contact: np.ndarray       # (3,) world point of the contact on the undeformed surface
    direction: np.ndarray     # (3,) unit world direction of the pull (press: into the tissue)


@dataclass
class PathSeg:
    """One piece of a tool path. ``a``/``b`` are (x, y, hover) in world metres."""

    kind: str                 # hold | move | dissect | press | pull | withdraw | absent | insert
    t0: float
    t1: float
    a: np.ndarray
    b: np.ndarray
    task: str = ""
    depth: float = 0.0        # press depth / pull length (m)
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    freq: float = 0.0         # dissect oscillation, press tremor (Hz)
    amp: float = 0.0          # dissect amplitude (m)
    angle: float = 0.0        # dissect main direction (rad)
    lift: float = 0.0         # move: extra height at mid-way (m)
    bend: float = 0.0         # move: sideways Bezier offset (m)

    @property
    def duration(self) -> float:
        return self.t1 - self.t0


class ToolPath:
    """A timed tip path with jaw opening, presence and tissue interaction (world frame)."""

    def __init__(self, name: str, surface: SurfaceFn, port: np.ndarray, segments: list[PathSeg]) -> None:
        if not segments:
            raise ValueError("a tool path needs at least one segment")
        self.name = name
        self.surface = surface
        self.port = np.asarray(port, float)
        self.segments = segments
        self._starts = np.array([s.t0 for s in segments])

    @property
    def duration(self) -> float:
        return self.segments[-1].t1

    def seg_at(self, t: float) -> PathSeg:
        i = int(np.searchsorted(self._starts, t, side="right")) - 1
        return self.segments[min(max(i, 0), len(self.segments) - 1)]

    def _world(self, xyh: np.ndarray) -> np.ndarray:
        x, y, h = float(xyh[0]), float(xyh[1]), float(xyh[2])
        return np.array([x, y, float(self.surface(x, y)) + max(h, PRESS_HOVER)])

    def _out_point(self, xyh: np.ndarray, s: float) -> np.ndarray:
        p = self._world(xyh)
        return p + 0.9 * s * (self.port - p)

    # ---------------------------------------------------------------- protocol (sim.world)
    def phase(self, t: float) -> str:
        return self.seg_at(t).kind

    def present(self, t: float) -> bool:
        return self.seg_at(t).kind != "absent"

    def tip_position(self, t: float) -> np.ndarray:
        s = self.seg_at(t)
        tl = min(max(t - s.t0, 0.0), s.duration)
        tau = tl / s.duration if s.duration > 0 else 1.0
        if s.kind == "hold":
            return self._world(s.a)
        if s.kind == "move":
            u = min_jerk(tau)
            d = s.b[:2] - s.a[:2]
            n = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
            c = 0.5 * (s.a[:2] + s.b[:2]) + s.bend * n
            xy = (1 - u) ** 2 * s.a[:2] + 2 * (1 - u) * u * c + u ** 2 * s.b[:2]
            h = s.a[2] + u * (s.b[2] - s.a[2]) + s.lift * math.sin(math.pi * tau)
            return self._world(np.array([xy[0], xy[1], h]))
        if s.kind == "dissect":
            ramp = 0.25
            env = min_jerk(min(tl, s.duration - tl) / ramp)
            ph = 2 * math.pi * s.freq * tl
            a = s.amp * env
            d = np.array([math.cos(s.angle), math.sin(s.angle)])
            n = np.array([-d[1], d[0]])
            xy = s.a[:2] + a * math.sin(ph) * d + 0.3 * a * math.sin(1.5 * ph + 0.7) * n
            h = s.a[2] * (0.5 + 0.5 * math.cos(ph))  # dips down to the tissue once a period
            return self._world(np.array([xy[0], xy[1], h]))
        if s.kind == "press":
            p = self._world(np.array([s.a[0], s.a[1], PRESS_HOVER]))
            push = self.port[:2] - p[:2]
            push = -push / max(float(np.linalg.norm(push)), 1e-9)   # forward, away from the port
            k = self._press_profile(s, tl)
            xy = p[:2] + push * 0.0015 * k
            return self._world(np.array([xy[0], xy[1], PRESS_HOVER]))
        if s.kind == "pull":
            p = self._world(np.array([s.a[0], s.a[1], PRESS_HOVER]))
            p = p + self._pull_profile(s, tl) * s.depth * s.direction
            p[2] = max(p[2], float(self.surface(p[0], p[1])) + PRESS_HOVER)
            return p
        if s.kind == "withdraw":
            return self._out_point(s.a, min_jerk(tau))
        if s.kind == "absent":
            return self._out_point(s.a, 1.0)
        if s.kind == "insert":
            return self._out_point(s.b, 1.0 - min_jerk(tau))
        raise ValueError(f"unknown path segment {s.kind!r}")

    def jaw_opening_deg(self, t: float) -> float:
        s = self.seg_at(t)
        tl = min(max(t - s.t0, 0.0), s.duration)
        if s.kind == "pull":
            g = 0.3
            if tl < g:
                return JAW_OPEN + (JAW_CLOSED - JAW_OPEN) * float(smoothstep(tl / g))
            if tl > s.duration - g:
                return JAW_CLOSED + (JAW_OPEN - JAW_CLOSED) * float(smoothstep((tl - s.duration + g) / g))
            return JAW_CLOSED
        if s.kind == "dissect":
            return 18.0 + 14.0 * math.sin(2 * math.pi * s.freq * 0.5 * tl)
        if s.kind == "press":
            return 10.0
        return 30.0

    # ---------------------------------------------------------------- interaction
    @staticmethod
    def _press_profile(s: PathSeg, tl: float) -> float:
        r = min(0.35, s.duration / 3)
        k = float(smoothstep(tl / r) * smoothstep((s.duration - tl) / r))
        return k * (1.0 + 0.2 * math.sin(2 * math.pi * (s.freq or 1.5) * tl))

    @staticmethod
    def _pull_profile(s: PathSeg, tl: float) -> float:
        g, rel = 0.3, 0.5
        if tl <= g or tl >= s.duration:
            return 0.0
        rise = 0.4 * (s.duration - g - rel)
        if tl < g + rise:
            return min_jerk((tl - g) / rise)
        if tl < s.duration - rel:
            return 1.0 + 0.05 * math.sin(2 * math.pi * 2.0 * (tl - g - rise))
        return 1.0 - min_jerk((tl - (s.duration - rel)) / rel)

    def interaction(self, t: float) -> Interaction | None:
        s = self.seg_at(t)
        tl = t - s.t0
        if tl < 0 or tl > s.duration:
            return None
        if s.kind == "press":
            amt = s.depth * self._press_profile(s, tl)
            c = self._world(np.array([s.a[0], s.a[1], 0.0]))
            c[2] = float(self.surface(c[0], c[1]))
            return Interaction("press", "press", amt, c, np.array([0.0, 0.0, -1.0])) if amt > 1e-5 else None
        if s.kind == "pull":
            amt = s.depth * self._pull_profile(s, tl)
            c = self._world(np.array([s.a[0], s.a[1], 0.0]))
            c[2] = float(self.surface(c[0], c[1]))
            return Interaction("pull", "pull", amt, c, s.direction) if amt > 1e-5 else None
        if s.kind == "dissect":
            env = min_jerk(min(tl, s.duration - tl) / 0.25)
            ph = 2 * math.pi * s.freq * tl
            amt = s.depth * env * 0.5 * (1.0 - math.cos(ph))
            p = self.tip_position(t)
            c = np.array([p[0], p[1], float(self.surface(p[0], p[1]))])
            return Interaction("press", "dissect", amt, c, np.array([0.0, 0.0, -1.0])) if amt > 1e-5 else None
        return None

    def interaction_intervals(self, dt: float = 0.01, level: float = 0.1) -> list[dict]:
        """True interaction intervals: where the contact amount is >= ``level`` x the segment peak."""
        out = []
        for s in self.segments:
            if s.kind not in ("press", "pull", "dissect") or s.depth <= 0:
                continue
            ts = np.arange(s.t0, s.t1 + 1e-9, dt)
            am = np.array([(ia.amount if (ia := self.interaction(float(t))) is not None else 0.0) for t in ts])
            if am.max() <= 0:
                continue
            on = np.nonzero(am >= level * am.max())[0]
            out.append({"type": "interaction", "subtype": "dissect" if s.kind == "dissect" else s.kind,
                        "t_s": round(float(ts[on[0]]), 3), "t_e": round(float(ts[on[-1]]), 3), "tool": self.name,
                        "peak_mm": round(1e3 * float(am.max()), 2), "task": s.task})
        return out


class PathBuilder:
    """Appends path segments end to end."""

    def __init__(self, start: Sequence[float], out: bool = False) -> None:
        self.t = 0.0
        self.p = np.array(start, float)
        self.out = out           # withdrawn out of the abdomen
        self.segments: list[PathSeg] = []
        self.task = ""

    def _add(self, kind: str, dur: float, b: np.ndarray | None = None, **kw: Any) -> None:
        b = self.p.copy() if b is None else np.asarray(b, float)
        self.segments.append(PathSeg(kind, self.t, self.t + float(dur), self.p.copy(), b.copy(), task=self.task, **kw))
        self.t += float(dur)
        if kind in ("move", "insert"):
            self.p = b.copy()

    def hold(self, dur: float) -> None:
        if dur > 1e-6:
            self._add("absent" if self.out else "hold", dur)

    def until(self, t: float) -> None:
        self.hold(t - self.t)

    def move(self, target: Sequence[float], speed: float, rng: np.random.Generator, lift: float = 0.0,
             min_dur: float = 0.6) -> None:
        target = np.asarray(target, float)
        dist = float(np.linalg.norm(target[:2] - self.p[:2]))
        dur = max(min_dur, 1.6 * dist / speed)
        self._add("move", dur, target, lift=lift, bend=float(rng.normal(0.0, 0.2)) * dist)

    def dissect(self, dur: float, rng: np.random.Generator, depth: float) -> None:
        f = float(rng.uniform(2.0, 4.0))
        dur = max(1.0 / f, round(dur * f) / f)
        self._add("dissect", dur, amp=float(rng.uniform(0.002, 0.003)), freq=f, angle=float(rng.uniform(0, math.pi)),
                  depth=depth)

    def press(self, dur: float, depth: float, rng: np.random.Generator) -> None:
        self._add("press", dur, depth=depth, freq=float(rng.uniform(1.0, 2.0)))

    def pull(self, dur: float, length: float, direction: np.ndarray) -> None:
        d = np.asarray(direction, float)
        self._add("pull", dur, depth=length, direction=d / np.linalg.norm(d))

    def withdraw(self, dur: float) -> None:
        self._add("withdraw", dur)
        self.out = True

    def insert(self, dur: float, target: Sequence[float]) -> None:
        self._add("insert", dur, np.asarray(target, float))
        self.out = False
