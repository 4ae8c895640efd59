"""Seeded simulated procedures with an expert camera operator: bags + truth sidecars.

Why: no expert recordings exist here, so the event parser, the strategy miner and the
direction predictor are developed on simulated procedures whose truth is known. A
procedure is a few minutes of surgery scripted from a seed (tasks: suturing,
dissection, instrument sweeps, two-instrument work, working-distance changes,
instrument exchange out of and back into the view, local and global changes of the
work site, bleeding that splatters the lens), image-space effects (sim/effects.py:
smoke, lens contamination, tissue deformation under the instrument), and the
privileged expert of sim/expert.py driving ControllerCore in predictor mode.

Output per procedure (``run_procedure``): a rosbag2 MCAP folder with only what a real
recording has (/camera/image_raw rgb8, /camera/camera_info, /joint_states at the
control rate; stamps = sim time from 0), written directly with lapcam_nodes.bag.BagWriter,
and ``<bag>/truth.json`` (format in docs/procedures.md) that mining never reads.
Everything is deterministic for a seed (no wall-clock input anywhere; bag chunks are
cut by size only).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from sim.effects import (LensContamination, SmokeEffect, SmokePuff, Splatter, deform_tissue, extraction_fade,
                         smoothstep)
from sim.scenario import min_jerk

SurfaceFn = Callable[[Any, Any], Any]

TASKS = ("overview", "suturing", "dissection", "sweep", "two_instruments", "inspect", "exchange", "local_shift",
         "global_transition", "contamination")
PRESS_HOVER = 0.0005      # m: tip touching the tissue while pressing / grasping
JAW_OPEN, JAW_CLOSED = 32.0, 4.0


# =========================================================================== tool paths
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

    def task(self, t: float) -> str:
        return self.seg_at(t).task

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


class _PathBuilder:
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


# =========================================================================== script
@dataclass
class Task:
    kind: str
    t0: float
    t1: float
    site: np.ndarray          # (2,) world xy of the work site
    distance: str             # working-distance class: close | mid | wide
    two_tools: bool = False
    note: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "t_s": round(self.t0, 3), "t_e": round(self.t1, 3),
                "site_xy": [round(float(v), 5) for v in self.site], "distance": self.distance,
                "two_tools": self.two_tools, "note": self.note}


@dataclass
class ProcedureScript:
    seed: int
    duration: float
    primary: ToolPath
    secondary: ToolPath
    tasks: list[Task]
    puffs: list[SmokePuff]
    splatters: list[Splatter]

    def task_at(self, t: float) -> Task:
        for tk in self.tasks:
            if tk.t0 <= t < tk.t1:
                return tk
        return self.tasks[-1]


@dataclass
class ProcedureConfig:
    """What to generate. Defaults: 150 s at 320 x 240, camera 15 fps, control 100 Hz."""

    duration: float = 150.0
    width: int = 320
    height: int = 240
    fps: float = 15.0
    control_hz: float = 100.0
    tasks: tuple[str, ...] | None = None   # fixed task order, "kind" or "kind:seconds" (tests); None: from the seed
    tissue_seed: int | None = None         # None: from the seed (a new anatomy per procedure)
    write_images: bool = True
    tissue_detail: float = 0.12            # fine tissue grain (WorldConfig.tissue_detail)
    texture_size: int = 2048               # tissue texture texels per side (tests: 512 builds faster)
    expert_overrides: dict = field(default_factory=dict)  # ExpertParams fields to override (tests)


@dataclass
class _Geom:
    anchor: np.ndarray       # (3,) home view centre on the tissue base plane
    surface: SurfaceFn
    port1: np.ndarray
    port2: np.ndarray
    ex: np.ndarray           # (2,) world xy direction of image +u at home
    ey: np.ndarray           # (2,) world xy direction of image +v at home


def _site_in_disk(rng: np.random.Generator, anchor: np.ndarray, r_max: float, near: np.ndarray | None = None,
                  dist: tuple[float, float] | None = None) -> np.ndarray:
    for _ in range(200):
        if near is None:
            a, r = rng.uniform(-math.pi, math.pi), math.sqrt(rng.uniform(0, r_max ** 2))
            p = anchor[:2] + r * np.array([math.cos(a), math.sin(a)])
        else:
            a, r = rng.uniform(-math.pi, math.pi), rng.uniform(*dist)
            p = near + r * np.array([math.cos(a), math.sin(a)])
        if np.linalg.norm(p - anchor[:2]) <= r_max:
            return p
    return anchor[:2].copy()


class _ScriptBuilder:
    """Composes the tasks of one procedure (both instruments, effects, task list)."""

    def __init__(self, seed: int, geom: _Geom, duration: float) -> None:
        self.rng = np.random.default_rng([int(seed), 4242])
        self.g = geom
        self.duration = float(duration)
        self.site = geom.anchor[:2].copy()
        h = lambda: float(self.rng.uniform(0.003, 0.006))  # noqa: E731
        self.hover = h
        self.p1 = _PathBuilder(self._pt(self.site, 0.004))
        self.p2 = _PathBuilder(self._pt(self.site + 0.015 * geom.ey * -1, 0.0), out=True)
        self.tasks: list[Task] = []
        self.puffs: list[SmokePuff] = []
        self.splatters: list[Splatter] = []
        self.n_smoke = 0

    # ---------------------------------------------------------------- helpers
    def _pt(self, xy: np.ndarray, r: float, hover: float | None = None) -> np.ndarray:
        a = self.rng.uniform(-math.pi, math.pi)
        rr = r * math.sqrt(self.rng.uniform(0, 1))
        p = np.asarray(xy, float) + rr * np.array([math.cos(a), math.sin(a)])
        return np.array([p[0], p[1], self.rng.uniform(0.003, 0.006) if hover is None else hover])

    def _pull_dir(self, port: np.ndarray, at: np.ndarray) -> np.ndarray:
        """Up and back toward the tool's own port, with some sideways scatter."""
        back = port[:2] - at[:2]
        back = back / np.linalg.norm(back)
        side = np.array([-back[1], back[0]]) * self.rng.normal(0.0, 0.5)
        d = np.array([back[0] + side[0], back[1] + side[1], self.rng.uniform(0.8, 1.6)])
        return d / np.linalg.norm(d)

    def _begin(self, kind: str, distance: str, two: bool = False, note: str = "") -> Task:
        tk = Task(kind, self.p1.t, self.p1.t, self.site.copy(), distance, two, note)
        self.p1.task = self.p2.task = kind
        self.tasks.append(tk)
        return tk

    def _end(self, tk: Task) -> None:
        t = max(self.p1.t, self.p2.t)
        self.p1.until(t)
        self.p2.until(t)
        tk.t1 = t

    def _second_in(self, dur: float = 1.5) -> None:
        if self.p2.out:
            self.p2.until(self.p1.t)
            tgt = self._pt(self.site + 0.014 * (self.g.ey * -1) + self.rng.normal(0, 0.004, 2), 0.002)
            self.p2.insert(dur, tgt)

    def _second_out(self, dur: float = 1.4) -> None:
        if not self.p2.out:
            self.p2.until(self.p1.t)
            self.p2.withdraw(dur)

    def _smoke(self, t_on: float, subtype: str | None = None) -> None:
        rng = self.rng
        if subtype is None:
            subtype = "severe" if (self.n_smoke % 2 == 1 or rng.random() < 0.3) else "mild"
        self.n_smoke += 1
        if subtype == "mild":
            puff = SmokePuff(t_on, float(rng.uniform(0.5, 1.0)), float(rng.uniform(1.0, 2.5)),
                             float(rng.uniform(2.0, 3.5)), float(rng.uniform(0.28, 0.4)), "mild")
        else:
            puff = SmokePuff(t_on, float(rng.uniform(0.6, 1.2)), float(rng.uniform(2.0, 3.5)),
                             float(rng.uniform(3.0, 4.5)), float(rng.uniform(0.6, 0.75)), "severe")
        puff.origin = (float(0.5 + rng.normal(0, 0.07)), float(0.5 + rng.normal(0, 0.07)))
        puff.drift = (float(rng.normal(0, 0.03)), float(rng.uniform(-0.05, -0.01)))
        puff.seed = int(rng.integers(1 << 30))
        self.puffs.append(puff)

    # ---------------------------------------------------------------- tasks
    def overview(self, dur: float) -> None:
        tk = self._begin("overview", "mid")
        self.p1.hold(0.8 * dur)
        self.p1.move(self._pt(self.site, 0.008), 0.01, self.rng)
        self.p1.until(tk.t0 + dur)
        self._end(tk)

    def suturing(self, dur: float) -> None:
        rng = self.rng
        two = rng.random() < 0.5
        tk = self._begin("suturing", "close", two)
        if two:
            self._second_in()
        line = rng.uniform(-math.pi, math.pi)
        d = np.array([math.cos(line), math.sin(line)])
        start = self.site + rng.normal(0, 0.003, 2)
        self.p1.move(np.array([*start, self.hover()]), 0.012, rng)
        k = 0
        while self.p1.t < tk.t0 + dur - 4.0:
            at = start + d * 0.004 * k
            self.p1.move(np.array([*at, self.hover()]), 0.01, rng, min_dur=0.7)
            self.p1.press(float(rng.uniform(1.2, 1.8)), float(rng.uniform(0.003, 0.005)), rng)
            self.p1.pull(float(rng.uniform(1.8, 2.6)), float(rng.uniform(0.008, 0.014)),
                         self._pull_dir(self.g.port1, at))
            self.p1.hold(float(rng.uniform(0.3, 0.8)))
            if two and k % 2 == 0:
                # The assistant's grasper gives counter-traction near the stitch.
                self.p2.until(self.p1.t - 2.0)
                at2 = at + 0.012 * (self.g.ey * -1) + rng.normal(0, 0.002, 2)
                self.p2.move(np.array([*at2, self.hover()]), 0.012, rng, min_dur=0.6)
                self.p2.pull(float(rng.uniform(1.6, 2.2)), float(rng.uniform(0.005, 0.009)),
                             self._pull_dir(self.g.port2, at2))
            k += 1
        self.p1.until(tk.t0 + dur)
        if two and rng.random() < 0.6:
            self._second_out()
        self._end(tk)

    def dissection(self, dur: float, smoke: bool | str = True) -> None:
        rng = self.rng
        tk = self._begin("dissection", "close" if rng.random() < 0.6 else "mid")
        first = True
        while self.p1.t < tk.t0 + dur - 2.0:
            tgt = self._pt(self.site, 0.008)
            self.p1.move(tgt, 0.012, rng, min_dur=0.5)
            t_d = self.p1.t
            self.p1.dissect(float(rng.uniform(1.5, 3.0)), rng, float(rng.uniform(0.0015, 0.0025)))
            if smoke and first:
                self._smoke(t_d + 0.3, smoke if isinstance(smoke, str) else None)
            first = False
            if rng.random() < 0.4:
                self.p1.press(float(rng.uniform(1.0, 1.6)), float(rng.uniform(0.002, 0.004)), rng)
            self.p1.hold(float(rng.uniform(0.3, 0.8)))
        self.p1.until(tk.t0 + dur)
        self._end(tk)

    def sweep(self, dur: float) -> None:
        """Slow instrument sweeps across the field, mostly along one image axis each."""
        rng = self.rng
        tk = self._begin("sweep", "mid" if rng.random() < 0.75 else "wide")
        while self.p1.t < tk.t0 + dur - 2.0:
            diag = (self.g.ex + rng.choice([-1.0, 1.0]) * self.g.ey) / math.sqrt(2)
            axis = [self.g.ex, self.g.ey, diag][int(rng.choice(3, p=[0.4, 0.35, 0.25]))]
            sgn = rng.choice([-1.0, 1.0])
            tgt_xy = self.site + sgn * axis * rng.uniform(0.025, 0.045) + rng.normal(0, 0.003, 2)
            if np.linalg.norm(tgt_xy - self.g.anchor[:2]) > 0.06:
                tgt_xy = self.site - sgn * axis * rng.uniform(0.02, 0.035)
            self.p1.move(np.array([*tgt_xy, self.hover()]), float(rng.uniform(0.012, 0.022)), rng)
            self.p1.hold(float(rng.uniform(0.4, 1.2)))
        self.p1.move(self._pt(self.site, 0.006), 0.015, rng)
        self.p1.until(tk.t0 + dur)
        self._end(tk)

    def two_instruments(self, dur: float) -> None:
        rng = self.rng
        tk = self._begin("two_instruments", "mid", True)
        self._second_in()
        # Second instrument retracts tissue (long pull), the primary works beside it.
        at2 = self.p2.p.copy()
        self.p2.until(self.p1.t + 1.0)
        self.p2.pull(float(min(dur - 4.0, rng.uniform(5.0, 8.0))), float(rng.uniform(0.008, 0.012)),
                     self._pull_dir(self.g.port2, at2))
        while self.p1.t < tk.t0 + dur - 3.0:
            tgt = self._pt(self.site + 0.01 * self.g.ey, 0.008)
            self.p1.move(tgt, 0.012, rng)
            if rng.random() < 0.5:
                self.p1.press(float(rng.uniform(1.0, 1.6)), float(rng.uniform(0.003, 0.005)), rng)
            else:
                self.p1.dissect(float(rng.uniform(1.2, 2.0)), rng, float(rng.uniform(0.0015, 0.0025)))
            self.p1.hold(float(rng.uniform(0.3, 1.0)))
        self.p1.until(tk.t0 + dur - 1.5)
        self._second_out()
        self._end(tk)

    def inspect(self, dur: float) -> None:
        """Close look at the site, then an overview: two working-distance changes."""
        rng = self.rng
        half = 0.5 * dur
        tk = self._begin("inspect", "close", note="close look")
        self.p1.move(self._pt(self.site, 0.004), 0.01, rng)
        self.p1.press(float(rng.uniform(1.0, 1.5)), float(rng.uniform(0.003, 0.005)), rng)
        self.p1.until(tk.t0 + half)
        self._end(tk)
        tk2 = self._begin("inspect", "wide", note="overview")
        self.p1.move(self._pt(self.site, 0.008), 0.01, rng)
        self.p1.until(tk2.t0 + half)
        self._end(tk2)

    def exchange(self, dur: float) -> None:
        """Instrument exchange: the primary leaves the view (and the abdomen) and comes back."""
        rng = self.rng
        relocate = rng.random() < 0.5
        tk = self._begin("exchange", "wide" if relocate else "mid")
        self.p1.withdraw(float(rng.uniform(1.3, 2.0)))
        self.p1.hold(float(min(max(dur - 7.0, 2.0), rng.uniform(2.5, 5.0))))
        if relocate:
            self.site = _site_in_disk(rng, self.g.anchor, 0.035, self.site, (0.03, 0.045))
            tk.note = "relocated"
            tk.site = self.site.copy()
        tgt = self._pt(self.site, 0.005)
        self.p1.insert(float(rng.uniform(1.5, 2.2)), tgt)
        self.p1.hold(float(rng.uniform(0.5, 1.0)))
        self._end(tk)
        if relocate:
            # The camera follows to the new site: a global transition, then a mid view.
            tk.kind = "global_transition"
            tk.distance = "wide"
        self.p1.task = self.p2.task = tk.kind
        rest = tk.t0 + dur - self.p1.t
        if rest > 0.5:
            tk2 = self._begin("exchange_work", "mid")
            self.p1.move(self._pt(self.site, 0.006), 0.01, rng)
            self.p1.until(tk2.t0 + rest)
            self._end(tk2)

    def local_shift(self, dur: float) -> None:
        rng = self.rng
        self.site = _site_in_disk(rng, self.g.anchor, 0.04, self.site, (0.015, 0.025))
        tk = self._begin("local_shift", self.tasks[-1].distance if self.tasks else "mid")
        self.p1.move(self._pt(self.site, 0.003), float(rng.uniform(0.012, 0.02)), rng)
        self.p1.press(float(rng.uniform(1.0, 1.5)), float(rng.uniform(0.003, 0.004)), rng)
        self.p1.until(tk.t0 + dur)
        self._end(tk)

    def global_transition(self, dur: float) -> None:
        rng = self.rng
        self.site = _site_in_disk(rng, self.g.anchor, 0.035, self.site, (0.035, 0.05))
        tk = self._begin("global_transition", "wide")
        self.p1.move(self._pt(self.site, 0.004), float(rng.uniform(0.025, 0.04)), rng,
                     lift=float(rng.uniform(0.006, 0.012)))
        self.p1.until(tk.t0 + 0.75 * dur)
        self._end(tk)
        tk2 = self._begin("settle", "mid")
        self.p1.hold(0.25 * dur)
        self._end(tk2)

    def contamination(self, dur: float) -> None:
        """Bleeding during dissection splatters the lens; the surgeon waits while it is cleaned."""
        rng = self.rng
        tk = self._begin("contamination", "close")
        self.p1.move(self._pt(self.site, 0.005), 0.012, rng)
        self.p1.dissect(float(rng.uniform(1.5, 2.2)), rng, float(rng.uniform(0.0015, 0.0025)))
        kind = "blood" if rng.random() < 0.6 else "fat"
        self.splatters.append(Splatter(self.p1.t, kind, float(rng.uniform(0.16, 0.3)),
                                       seed=int(rng.integers(1 << 30)),
                                       centre=(float(rng.uniform(0.3, 0.7)), float(rng.uniform(0.3, 0.7)))))
        self.p1.hold(dur - (self.p1.t - tk.t0))
        self._end(tk)
        tk.note = kind


_DURATIONS = {"overview": (3.0, 5.0), "suturing": (18.0, 26.0), "dissection": (9.0, 15.0), "sweep": (8.0, 13.0),
              "two_instruments": (15.0, 22.0), "inspect": (10.0, 14.0), "exchange": (9.0, 13.0),
              "local_shift": (4.0, 6.0), "global_transition": (6.0, 9.0), "contamination": (22.0, 26.0)}
_MANDATORY = ("suturing", "dissection", "sweep", "two_instruments", "inspect", "exchange", "local_shift",
              "global_transition", "contamination", "dissection")
_FILLERS = ("dissection", "sweep", "suturing", "local_shift", "inspect")


def build_script(seed: int, geom: _Geom, cfg: ProcedureConfig) -> ProcedureScript:
    """Draw the task sequence of a procedure and build both tool paths and the effects."""
    b = _ScriptBuilder(seed, geom, cfg.duration)
    rng = b.rng
    if cfg.tasks is not None:
        order = list(cfg.tasks)
        scale = 1.0
    else:
        order = list(_MANDATORY)
        rng.shuffle(order)
        # Contamination needs ~25 s of the procedure after it; not first (view-quality warm-up).
        order.remove("contamination")
        order.insert(int(rng.integers(1, max(2, len(order) - 1))), "contamination")
        mean = sum(np.mean(_DURATIONS[k]) for k in order) + 4.0
        while mean < cfg.duration - 8.0:
            extra = str(rng.choice(_FILLERS))
            order.insert(int(rng.integers(1, len(order) + 1)), extra)
            mean += np.mean(_DURATIONS[extra])
        scale = max(0.6, min(1.2, (cfg.duration - 4.0) / mean))
    b.overview(3.0 if cfg.tasks is None else 2.0)
    smoke_kinds = ["mild", "severe"]
    for item in order:
        kind, _, fixed = item.partition(":")
        if kind not in _DURATIONS:
            raise ValueError(f"unknown task {kind!r}; known: {', '.join(_DURATIONS)}")
        left = cfg.duration - b.p1.t
        if left < 2.0:
            break
        lo, hi = _DURATIONS[kind]
        dur = min(float(fixed) if fixed else float(rng.uniform(lo, hi)) * scale, left)
        if kind == "contamination" and cfg.tasks is None and left < 24.0:
            continue
        if kind == "dissection":
            b.dissection(dur, smoke_kinds.pop(0) if smoke_kinds else True)
        else:
            getattr(b, kind)(dur)
    t_end = cfg.duration
    if b.p1.t < t_end:
        tk = b._begin("overview", "mid")
        b.p1.until(t_end)
        b._end(tk)
    b.p2.until(max(t_end, b.p1.t))
    prim = ToolPath("primary", geom.surface, geom.port1, b.p1.segments)
    sec = ToolPath("secondary", geom.surface, geom.port2, b.p2.segments)
    puffs = [p for p in b.puffs if p.t_on < cfg.duration - 0.5]
    spl = [s for s in b.splatters if s.t_on < cfg.duration - 0.5]
    return ProcedureScript(int(seed), cfg.duration, prim, sec, b.tasks, puffs, spl)


# =========================================================================== event responses
RESPONSE_MIN_SHARE = 0.3


def event_responses(events: Sequence[dict], strategies: Sequence[dict],
                    min_share: float = RESPONSE_MIN_SHARE) -> list[dict]:
    """For each truth event, the strategy the expert answered it with (what an annotator writes).

    The expert acts on situations, so its response to an event is what it commanded
    during the event's interval: the time share of every strategy over [t_s, t_e]
    (``response_shares``) and one ``response``:
      contamination -> contamination_withdrawal when the expert withdrew for it;
      visibility    -> visibility_mild_retreat when the expert retreated during it;
      depth         -> the strategy whose dz moved the camera the event's way (advance:
                       dz = +1, retreat: dz = -1) when it holds >= ``min_share`` of the
                       interval, else as interaction (the depth change came from panning);
      interaction   -> the non-hold strategy with the largest share when that share
                       is >= ``min_share``, else stable_hold (the expert held while the
                       tool worked).
    A pure function of the sidecar's own ``events`` and ``strategies``, so an older
    sidecar can be given the same labels (scripts/label_truth_responses.py).
    """
    from sim.expert import STRATEGY_CLUSTER

    iv = [(float(s["t_s"]), float(s["t_e"]), s["strategy"], s.get("direction", [0, 0, 0])) for s in strategies]
    out = []
    for e in events:
        ts, te = float(e["t_s"]), float(e["t_e"])
        dur = max(te - ts, 1e-9)
        share: dict[str, float] = {}
        dz_share: dict[int, dict[str, float]] = {1: {}, -1: {}}
        for a, b, name, d in iv:
            o = min(te, b) - max(ts, a)
            if o <= 0:
                continue
            share[name] = share.get(name, 0.0) + o / dur
            dz = int(d[2]) if len(d) > 2 else 0
            if dz:
                dz_share[dz][name] = dz_share[dz].get(name, 0.0) + o / dur
        moving = {k: v for k, v in share.items() if k != "stable_hold"}
        best = max(moving.items(), key=lambda kv: (kv[1], kv[0]), default=("stable_hold", 0.0))
        kind = e.get("type")
        if kind == "contamination":
            resp = "contamination_withdrawal" if share.get("contamination_withdrawal", 0) > 0 else "stable_hold"
        elif kind == "visibility":
            resp = "visibility_mild_retreat" if share.get("visibility_mild_retreat", 0) > 0 else "stable_hold"
        else:
            resp = best[0] if best[1] >= min_share else "stable_hold"
            if kind == "depth":
                want = 1 if e.get("subtype") == "advance" else -1
                dzb = max(dz_share[want].items(), key=lambda kv: (kv[1], kv[0]), default=("", 0.0))
                if dzb[1] >= min_share:
                    resp = dzb[0]
        out.append({**e, "response": resp, "response_cluster": STRATEGY_CLUSTER[resp],
                    "response_shares": {k: round(v, 3) for k, v in sorted(share.items(), key=lambda kv: -kv[1])}})
    return out


# =========================================================================== depth events
def depth_events(t: np.ndarray, z: np.ndarray, rel_min: float = 0.08, t_min: float = 0.6,
                 cutoff_hz: float = 2.5) -> list[dict]:
    """Advance / retreat intervals of the true working distance.

    z is low-passed (Butterworth, ``cutoff_hz``, zero phase); an event is a maximal
    interval where the filtered z moves monotonically (speed above 1 % of median(z)
    per second, gaps up to 0.3 s bridged) whose net change is at least ``rel_min`` x
    median(z) and which lasts at least ``t_min``.
    """
    from scipy.signal import butter, filtfilt

    ok = np.isfinite(z)
    if ok.sum() < 10:
        return []
    zi = np.interp(t, t[ok], z[ok])
    fs = 1.0 / float(np.median(np.diff(t)))
    bb, aa = butter(2, min(cutoff_hz / (0.5 * fs), 0.95))
    zf = filtfilt(bb, aa, zi) if len(zi) > 12 else zi
    med = float(np.median(zi))
    v = np.gradient(zf, t)
    sgn = np.where(v > 0.01 * med, 1, np.where(v < -0.01 * med, -1, 0))
    out = []
    i, n = 0, len(t)
    while i < n:
        if sgn[i] == 0:
            i += 1
            continue
        s, j = sgn[i], i
        while True:
            k = j + 1
            while k < n and sgn[k] == s:
                k += 1
            # bridge a short gap of zeros followed by the same sign
            g = k
            while g < n and sgn[g] == 0 and t[g] - t[k - 1] <= 0.3:
                g += 1
            if g < n and sgn[g] == s and g > k:
                j = g
                continue
            j = k - 1
            break
        dz = zf[j] - zf[i]
        if abs(dz) >= rel_min * med and t[j] - t[i] >= t_min:
            out.append({"type": "depth", "subtype": "advance" if dz < 0 else "retreat", "t_s": round(float(t[i]), 3),
                        "t_e": round(float(t[j]), 3), "dz_mm": round(1e3 * float(dz), 2),
                        "rel": round(float(dz) / med, 4)})
        i = j + 1
    return out


# =========================================================================== deterministic CDR
class _Cdr:
    """Little-endian CDR (XCDR1) writer with zeroed padding.

    Why not rclpy.serialization.serialize_message: it leaves the alignment padding
    bytes uninitialised (they differ from run to run), so bags of the same seed would
    differ byte-wise. The three message types a procedure records are encoded here;
    tests check that rclpy deserialises them to the same messages.
    """

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")   # CDR_LE encapsulation

    def _align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf += int(v).to_bytes(4, "little", signed=False)

    def i32(self, v: int) -> None:
        self._align(4)
        self.buf += int(v).to_bytes(4, "little", signed=True)

    def u8(self, v: int) -> None:
        self.buf.append(int(v) & 0xFF)

    def string(self, s: str) -> None:
        b = s.encode("utf-8") + b"\x00"
        self.u32(len(b))
        self.buf += b

    def f64_seq(self, vals: Sequence[float], fixed: bool = False) -> None:
        if not fixed:
            self.u32(len(vals))
        if len(vals):
            self._align(8)
            self.buf += np.asarray(vals, "<f8").tobytes()

    def header(self, t_ns: int, frame_id: str) -> None:
        self.i32(t_ns // 1_000_000_000)
        self.u32(t_ns % 1_000_000_000)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def cdr_joint_state(t_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float]) -> bytes:
    c = _Cdr()
    c.header(t_ns, "")
    c.u32(len(names))
    for n in names:
        c.string(n)
    c.f64_seq(position)
    c.f64_seq(velocity)
    c.f64_seq([])
    return c.bytes()


def cdr_image_rgb8(t_ns: int, frame_id: str, rgb: np.ndarray) -> bytes:
    h, w = rgb.shape[:2]
    c = _Cdr()
    c.header(t_ns, frame_id)
    c.u32(h)
    c.u32(w)
    c.string("rgb8")
    c.u8(0)
    c.u32(3 * w)
    data = np.ascontiguousarray(rgb, np.uint8).tobytes()
    c.u32(len(data))
    c.buf += data
    return c.bytes()


def cdr_camera_info(t_ns: int, frame_id: str, K: np.ndarray, width: int, height: int) -> bytes:
    K = np.asarray(K, float).reshape(3, 3)
    P = np.zeros((3, 4))
    P[:, :3] = K
    c = _Cdr()
    c.header(t_ns, frame_id)
    c.u32(height)
    c.u32(width)
    c.string("plumb_bob")
    c.f64_seq([0.0] * 5)
    c.f64_seq(K.reshape(9), fixed=True)
    c.f64_seq(np.eye(3).reshape(9), fixed=True)
    c.f64_seq(P.reshape(12), fixed=True)
    c.u32(0)
    c.u32(0)
    for _ in range(4):   # roi: x_offset, y_offset, height, width
        c.u32(0)
    c.u8(0)              # do_rectify
    return c.bytes()


# =========================================================================== runner
@dataclass
class ProcedureResult:
    bag: Path
    truth: dict
    wall_s: float
    frames: int


def _round_list(a: np.ndarray, nd: int) -> list:
    return np.round(np.asarray(a, float), nd).tolist()


def run_procedure(seed: int, out_dir: str | Path, cfg: ProcedureConfig | None = None,
                  name: str | None = None) -> ProcedureResult:
    """Simulate one procedure and write its bag folder ``out_dir/name`` plus ``truth.json``."""
    import yaml
    from rclpy.qos import qos_profile_sensor_data

    from lapcam_nodes.core.controller import ControllerCore
    from lapcam_nodes.core.kinematics import ScopeKinematics
    from lapcam_nodes.bag import BagWriter
    from lapcam_nodes.bag.writer import qos_from_rclpy
    from lapcam_nodes.core.camera import CameraModel
    from sim.expert import ExpertLaw, ExpertOperator, ExpertParams, Observation, controller_params_from_yaml, \
        horizon_roll, strategy_intervals
    from sim.world import REPO_ROOT, SimWorld, WorldConfig

    cfg = cfg or ProcedureConfig()
    wall0 = time.perf_counter()
    name = name or f"proc_{int(seed):04d}"
    bag_dir = Path(out_dir) / name
    robot = yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())["/**"]["ros__parameters"]
    cam = CameraModel.from_params(yaml.safe_load((REPO_ROOT / "config" / "camera.yaml").read_text())) \
        .scaled(cfg.width, cfg.height)
    tissue_seed = int(cfg.tissue_seed if cfg.tissue_seed is not None else 1000 + int(seed) % 997)
    world = SimWorld(WorldConfig.from_yaml(camera=cam, scenario="dwell", seed=int(seed), tissue_seed=tissue_seed,
                                           second_instrument=True, tissue_detail=cfg.tissue_detail,
                                           texture_size=int(cfg.texture_size)))
    try:
        T0 = world.camera_pose_matrix()
        ex = T0[:2, 0] / np.linalg.norm(T0[:2, 0])
        ey = T0[:2, 1] / np.linalg.norm(T0[:2, 1])
        geom = _Geom(world.anchor.copy(), world.tissue.height, world.port.copy(), world.port2.copy(), ex, ey)
        script = build_script(int(seed), geom, cfg)
        world.set_tool_path(script.primary)
        world.set_second_tool_path(script.secondary)
        smoke = SmokeEffect(script.puffs, cfg.width, cfg.height)
        lens = LensContamination(script.splatters, cfg.width, cfg.height)

        ep = ExpertParams.sample(int(seed))
        for k, v in cfg.expert_overrides.items():
            if not hasattr(ep, k):
                raise TypeError(f"unknown ExpertParams field {k!r}")
            setattr(ep, k, type(getattr(ep, k))(v))
        s_u = ep.step_frac * cfg.width
        params = controller_params_from_yaml(mode="predictor", rate_hz=cfg.control_hz, s_u=s_u, s_v=s_u,
                                             s_z_mm=ep.s_z_mm)
        kin = ScopeKinematics(str(REPO_ROOT / robot["urdf_path"]), robot["joint_names"])
        ctl = ControllerCore(params, kin, cam.K, (cfg.width, cfg.height), np.array(robot["trocar_xyz"]),
                             robot["scope_length"], robot["lambda_initial"])
        law = ExpertLaw(params.gains, robot["lambda_initial"], k_lambda=ep.k_lambda)
        ctl.law = law
        expert = ExpertOperator(ep, cfg.width, cfg.height, robot["scope_length"],
                                lateral_speed_px=float(params.gains.k_f[0]) * s_u,
                                lambda_max=float(params.limits.lam_max))
        names = list(robot["joint_names"])
        roll0 = horizon_roll(T0[:3, :3])

        bag = BagWriter(bag_dir, flush_interval_s=None, chunk_size=4 * 1024 * 1024)
        sensor = [qos_from_rclpy(qos_profile_sensor_data)]
        bag.add_topic("/camera/image_raw", "sensor_msgs/msg/Image", sensor)
        bag.add_topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo", sensor)
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", sensor)

        dt = 1.0 / cfg.control_hz
        n_steps = int(round(cfg.duration * cfg.control_hz))
        decide_every = max(1, int(round(cfg.control_hz / ep.decision_hz)))
        next_frame = 0.0
        fr: dict[str, list] = {k: [] for k in ("t", "z", "lam", "roll", "uv1", "in1", "uv2", "in2", "smoke",
                                                "cont", "fade", "cam")}
        tr = None
        for i in range(n_steps):
            t = i * dt
            t_ns = int(round(t * 1e9))
            q = world.q
            ctl.set_joint_state(t, names, q)
            bag.write("/joint_states", cdr_joint_state(t_ns, names, q, world.qdot), t_ns)
            frame = t + 1e-9 >= next_frame
            decide = i % decide_every == 0
            if frame or decide:
                tr = world.truth()
                T = world.camera_pose_matrix()
                z = world.working_distance()
                roll = math.degrees(math.remainder(horizon_roll(T[:3, :3]) - roll0, 2 * math.pi))
                lam = tr.lambda_ratio
                fade = 0.0
                if expert.mode.startswith("c_"):
                    lo = expert.lambda_clean - 0.05
                    fade = 1.0 if expert.mode == "c_clean" else float(smoothstep((lam - lo) / 0.05))
            if frame:
                next_frame += 1.0 / cfg.fps
                img, _, mask = world.render_with_labels()
                for path in (script.primary, script.secondary):
                    if path is script.secondary and not tr.second_present:
                        continue
                    ia = path.interaction(t)
                    if ia is not None:
                        img = _apply_deformation(img, mask, ia, T, cam)
                img = smoke.apply(img, t)
                img = lens.apply(img, t)
                img = extraction_fade(img, fade)
                if cfg.write_images:
                    bag.write("/camera/image_raw", cdr_image_rgb8(t_ns, "camera_optical", img), t_ns)
                    bag.write("/camera/camera_info", cdr_camera_info(t_ns, "camera_optical", cam.K, cfg.width,
                                                                     cfg.height), t_ns)
                ctl.set_image(t, cfg.width, cfg.height)
                vis = tr.tip_in_view and fade < 0.5
                ctl.set_tool(t, vis, float(tr.tip_uv[0]) if vis else math.nan,
                             float(tr.tip_uv[1]) if vis else math.nan, 1.0 if vis else 0.0)
                fr["t"].append(t)
                fr["z"].append(z)
                fr["lam"].append(lam)
                fr["roll"].append(roll)
                fr["uv1"].append(tr.tip_uv.tolist())
                fr["in1"].append(bool(tr.tip_in_view))
                fr["uv2"].append(tr.second_tip_uv.tolist() if tr.second_tip_uv is not None else [math.nan] * 2)
                fr["in2"].append(bool(tr.second_tip_in_view))
                fr["smoke"].append(smoke.density(t))
                fr["cont"].append(float(lens.coverage_map(t).mean()) if lens.any_active(t) else 0.0)
                fr["fade"].append(fade)
                fr["cam"].append(T[:3, 3].tolist())
            if decide:
                tk = script.task_at(t)
                site = np.array([tk.site[0], tk.site[1], float(world.tissue.height(*tk.site))])
                R = T[:3, :3]
                pc = R.T @ (site - T[:3, 3])
                site_uv = cam.project(pc) if pc[2] > 1e-3 else None
                ob = Observation(
                    t=t, uv1=tr.tip_uv.copy() if tr.tip_in_view else None, present1=tr.tool_present,
                    uv2=tr.second_tip_uv.copy() if tr.second_tip_in_view else None, present2=tr.second_present,
                    z=z, lam=lam, roll_deg=roll, smoke=smoke.density(t), contaminated=lens.any_active(t),
                    task=tk.kind, distance=tk.distance, site_uv=site_uv, two_tools=tk.two_tools)
                cmd = expert.update(t, ob, lam)
                if expert.request_clean:
                    lens.clean(t)
                    expert.request_clean = False
                ctl.p.s_z_mm = ep.withdraw_s_z_mm if cmd.strategy == "contamination_withdrawal" else ep.s_z_mm
                law.droll = cmd.droll
                ctl.set_direction(t, cmd.du, cmd.dv, cmd.dz, "expert", ttl=0.25, strategy=cmd.strategy)
            out = ctl.step(t)
            world.step(dt, out.qdot)
        bag.close()
    finally:
        world.close()

    # ---------------------------------------------------------------- truth sidecar
    ft = np.array(fr["t"])
    zt = np.array(fr["z"], float)
    events: list[dict] = []
    for path in (script.primary, script.secondary):
        events += path.interaction_intervals()
    for p in script.puffs:
        ts, te = p.interval()
        events.append({"type": "visibility", "subtype": p.subtype, "t_s": round(ts, 3),
                       "t_e": round(min(te, cfg.duration), 3), "peak_density": round(p.peak, 3)})
    for s in script.splatters:
        events.append({"type": "contamination", "subtype": s.kind, "t_s": round(s.t_on, 3),
                       "t_e": round(s.t_clean if s.t_clean is not None else cfg.duration, 3),
                       "cleaned": s.t_clean is not None, "coverage": round(s.coverage, 3)})
    events += depth_events(ft, zt)
    events.sort(key=lambda e: (e["t_s"], e["type"]))
    strategies = strategy_intervals(expert.log, cfg.duration)
    events = event_responses(events, strategies)
    in1 = np.array(fr["in1"])
    fade = np.array(fr["fade"])
    present = np.array([script.primary.present(float(t)) for t in ft])
    usable = present & (fade < 0.5)
    truth = {
        "format": "lapcam-procedure-truth/1",
        "seed": int(seed),
        "duration": cfg.duration,
        "fps": cfg.fps,
        "control_hz": cfg.control_hz,
        "resolution": [cfg.width, cfg.height],
        "tissue_seed": tissue_seed,
        "camera_K": np.asarray(cam.K).round(6).tolist(),
        "expert": ep.to_dict(),
        "controller": {"mode": "predictor", "source": "expert", "law": "ExpertLaw (IBVS-RCM + held-depth row + "
                       "roll-rate row, sim/expert.py)", "s_u_px": round(s_u, 3), "s_z_mm": round(ep.s_z_mm, 3),
                       "k_f": list(params.gains.k_f)},
        "events": events,
        "strategies": strategies,
        "expert_stalls": [{"t": round(t, 2), "what": w} for t, w in expert.stalls],
        "tasks": [tk.to_dict() for tk in script.tasks],
        "depth": {"t": _round_list(ft, 3), "z": _round_list(zt, 5)},
        "frames": {
            "t": _round_list(ft, 3),
            "lambda": _round_list(fr["lam"], 5),
            "roll_deg": _round_list(fr["roll"], 2),
            "camera_xyz": _round_list(fr["cam"], 5),
            "primary_uv": _round_list(fr["uv1"], 2),
            "primary_in_view": [bool(v) for v in in1],
            "secondary_uv": _round_list(fr["uv2"], 2),
            "secondary_in_view": [bool(v) for v in fr["in2"]],
            "smoke_density": _round_list(fr["smoke"], 4),
            "contamination_coverage": _round_list(fr["cont"], 4),
            "scope_out_fade": _round_list(fade, 3),
        },
        "summary": {
            "frames": int(len(ft)),
            "primary_in_view_fraction": round(float(in1.mean()), 4) if len(in1) else 0.0,
            "primary_in_view_when_usable": round(float(in1[usable].mean()), 4) if usable.any() else 0.0,
            "median_working_distance_mm": round(1e3 * float(np.nanmedian(zt)), 2),
            "wall_s": round(time.perf_counter() - wall0, 2),
        },
    }
    (bag_dir / "truth.json").write_text(json.dumps(_nan_to_none(truth), separators=(",", ":")))
    return ProcedureResult(bag_dir, truth, time.perf_counter() - wall0, len(ft))


def _nan_to_none(o: Any) -> Any:
    if isinstance(o, float):
        return None if not math.isfinite(o) else o
    if isinstance(o, dict):
        return {k: _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_nan_to_none(v) for v in o]
    return o


def _apply_deformation(img: np.ndarray, mask: np.ndarray, ia: Interaction, T: np.ndarray, cam) -> np.ndarray:
    """Project one contact into the image and warp the tissue around it."""
    R, c = T[:3, :3], T[:3, 3]
    pc = R.T @ (ia.contact - c)
    if pc[2] <= 0.01:
        return img
    uv = cam.project(pc)
    if not (-0.2 * cam.width < uv[0] < 1.2 * cam.width and -0.2 * cam.height < uv[1] < 1.2 * cam.height):
        return img
    f = float(cam.K[0, 0])
    if ia.kind == "press":
        radius = f * 0.011 / pc[2]
        amount = f * 0.9 * ia.amount / pc[2]
        return deform_tissue(img, mask, uv, radius, amount, "press")
    p2 = R.T @ (ia.contact + ia.direction * ia.amount - c)
    if p2[2] <= 0.01:
        return img
    d = cam.project(p2) - uv
    amount = float(np.linalg.norm(d))
    radius = f * 0.009 / pc[2]
    return deform_tissue(img, mask, uv, radius, amount, "pull", d / max(amount, 1e-9))
