"""Scripted, seeded instrument-tip paths (functions of time) for the simulator.

Why scripted rather than simulated: the camera controller is evaluated against tool
motions with known character (slow sweeps it should follow, dissection jitter it
should ignore, jumps it should catch up with), and a seed reproduces a run exactly.

A path is a list of segments, each a function of time in a local tissue frame:
offsets (dx, dy) in metres from ``anchor_xyz`` (world x, y) and a hover height above
the tissue surface. With ``surface_height(x, y)`` (the world passes its tissue
relief) the tip rides the surface; without it the surface is the plane z = anchor z.

Segment kinds: ``sweep`` (slow, curved, min-jerk), ``dwell`` (static), ``dissect``
(small fast oscillation, ~5 mm peak to peak at 2-4 Hz with small dips toward the
tissue), ``jump`` (relocation over ~0.3 s with a lift). Positions, and velocities
except at the start/end of a jump, are continuous.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

SurfaceFn = Callable[[float, float], float]

SCENARIOS = ("sweep", "dwell", "jumps", "dissect", "spread")
TWO_INSTRUMENT_SCENARIOS = ("spread",)     # these also script the second instrument

# Home view geometry (0-degree scope, config/robot.yaml): the view on tissue reaches
# about 47 mm along world +-y (image top/bottom) and 52 mm along world -x (image
# right) from the anchor, 99 mm along +x (image left). Excursions in "sweep" go out
# to ~50-56 mm in the short directions so that a camera that does not move loses
# the tip, while a camera pivoting about the trocar can keep it.
_EXCURSION_ANGLES = (math.pi / 2, -math.pi / 2, math.pi, 0.75 * math.pi, -0.75 * math.pi)


def min_jerk(s: float) -> float:
    """0 -> 1 with zero velocity and acceleration at both ends."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class Segment:
    """One piece of a path; ``p0``/``p1`` are (dx, dy, hover) in metres."""

    kind: str
    t0: float
    duration: float
    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    ctrl: tuple[float, float] = (0.0, 0.0)   # sweep: Bezier control point offset (dx, dy)
    amp: float = 0.0                          # dissect: amplitude (m)
    freq: float = 0.0                         # dissect: Hz
    direction: float = 0.0                    # dissect: angle of the main oscillation (rad)
    lift: float = 0.0                         # jump: extra height at mid-jump (m)

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def offset(self, t: float) -> np.ndarray:
        """(dx, dy, hover) at absolute time t (clamped to the segment)."""
        tau = 0.0 if self.duration <= 0 else min(max((t - self.t0) / self.duration, 0.0), 1.0)
        p0, p1 = np.array(self.p0), np.array(self.p1)
        if self.kind == "dwell":
            return p0
        if self.kind == "sweep":
            s = min_jerk(tau)
            c = 0.5 * (p0[:2] + p1[:2]) + np.array(self.ctrl)
            xy = (1 - s) ** 2 * p0[:2] + 2 * (1 - s) * s * c + s ** 2 * p1[:2]
            return np.array([xy[0], xy[1], p0[2] + s * (p1[2] - p0[2])])
        if self.kind == "jump":
            s = min_jerk(tau)
            out = p0 + s * (p1 - p0)
            out[2] += self.lift * math.sin(math.pi * tau)
            return out
        if self.kind == "dissect":
            tl = t - self.t0
            ramp = 0.25  # s, amplitude ramps in/out so the motion starts and ends at rest
            env = min_jerk(min(tl, self.duration - tl) / ramp) if self.duration > 0 else 0.0
            ph = 2 * math.pi * self.freq * tl
            a = self.amp * env
            d = np.array([math.cos(self.direction), math.sin(self.direction)])
            n = np.array([-d[1], d[0]])
            xy = p0[:2] + a * math.sin(ph) * d + 0.3 * a * math.sin(1.5 * ph + 0.7) * n
            hover = p0[2] - 0.4 * a * (1.0 - math.cos(ph))  # small dips toward the tissue
            return np.array([xy[0], xy[1], hover])
        raise ValueError(f"unknown segment kind {self.kind!r}")


@dataclass
class Scenario:
    """A timed tip path. ``tip_position(t)`` is in world coordinates (m)."""

    name: str
    seed: int
    anchor_xyz: np.ndarray
    segments: list[Segment]
    surface_height: SurfaceFn | None = None
    min_hover: float = 0.001   # m, never closer than this to the tissue surface
    _starts: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.anchor_xyz = np.asarray(self.anchor_xyz, dtype=float).reshape(3)
        if not self.segments:
            raise ValueError("a scenario needs at least one segment")
        self._starts = np.array([s.t0 for s in self.segments])

    @property
    def duration(self) -> float:
        return self.segments[-1].t1

    def segment_at(self, t: float) -> Segment:
        """Segment active at time t (first before 0, last after the end)."""
        i = int(np.searchsorted(self._starts, t, side="right")) - 1
        return self.segments[min(max(i, 0), len(self.segments) - 1)]

    def phase(self, t: float) -> str:
        """Kind of motion at time t (``sweep``/``dwell``/``dissect``/``jump``)."""
        return self.segment_at(t).kind

    def offset(self, t: float) -> np.ndarray:
        """(dx, dy, hover) at time t; after the end the tip stays where it stopped."""
        return self.segment_at(t).offset(t)

    def tip_position(self, t: float) -> np.ndarray:
        dx, dy, hover = self.offset(float(t))
        x, y = self.anchor_xyz[0] + dx, self.anchor_xyz[1] + dy
        z0 = self.anchor_xyz[2] if self.surface_height is None else float(self.surface_height(x, y))
        return np.array([x, y, z0 + max(hover, self.min_hover)])

    def sample(self, dt: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
        """(times, positions (N, 3)) over the whole scenario, for plots and checks.

        Same values as ``tip_position`` at each time, with the surface evaluated in one
        vectorised call.
        """
        ts = np.arange(0.0, self.duration + 1e-9, dt)
        off = np.array([self.offset(float(t)) for t in ts])
        x, y = self.anchor_xyz[0] + off[:, 0], self.anchor_xyz[1] + off[:, 1]
        z0 = (np.full_like(x, self.anchor_xyz[2]) if self.surface_height is None
              else np.asarray(self.surface_height(x, y), dtype=float))
        return ts, np.stack([x, y, z0 + np.maximum(off[:, 2], self.min_hover)], axis=1)


# --------------------------------------------------------------------------- builders
class _Builder:
    """Appends segments end to end, tracking the current position."""

    def __init__(self, start: Sequence[float]) -> None:
        self.t = 0.0
        self.p = tuple(float(v) for v in start)
        self.segments: list[Segment] = []

    def add(self, kind: str, duration: float, p1: Sequence[float] | None = None, **kw: float) -> None:
        p1t = self.p if p1 is None else tuple(float(v) for v in p1)
        self.segments.append(Segment(kind, self.t, float(duration), self.p, p1t, **kw))
        self.t += float(duration)
        self.p = p1t if kind != "dissect" else self.p

    def sweep(self, rng: np.random.Generator, target: Sequence[float], speed: float) -> None:
        dist = math.dist(self.p[:2], target[:2])
        dur = max(1.5, 1.4 * dist / speed)  # min-jerk peak speed is 1.875x the mean
        bend = rng.normal(0.0, 0.25) * dist
        d = np.array(target[:2]) - np.array(self.p[:2])
        n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
        self.add("sweep", dur, target, ctrl=tuple(float(v) for v in bend * n))

    def dissect(self, rng: np.random.Generator, duration: float) -> None:
        f = float(rng.uniform(2.0, 4.0))
        dur = max(1.0 / f, round(duration * f) / f)  # whole periods: ends where it started
        self.add("dissect", dur, None, amp=float(rng.uniform(0.0022, 0.0028)), freq=f,
                 direction=float(rng.uniform(0, math.pi)))

    def jump(self, rng: np.random.Generator, target: Sequence[float]) -> None:
        self.add("jump", float(rng.uniform(0.25, 0.35)), target, lift=float(rng.uniform(0.004, 0.008)))


def _point(rng: np.random.Generator, r_min: float, r_max: float, hover: tuple[float, float] = (0.003, 0.007),
           angle: float | None = None, angle_jitter: float = 0.0) -> tuple[float, float, float]:
    a = float(rng.uniform(-math.pi, math.pi)) if angle is None else angle + float(rng.normal(0, angle_jitter))
    r = float(math.sqrt(rng.uniform(r_min ** 2, r_max ** 2)))
    return (r * math.cos(a), r * math.sin(a), float(rng.uniform(*hover)))


def _sweep(rng: np.random.Generator, min_duration: float) -> list[Segment]:
    b = _Builder(_point(rng, 0.0, 0.008))  # starts near the view centre: in view at t = 0
    b.add("dwell", 2.0)
    k = 0
    while b.t < min_duration:
        k += 1
        if k % 3 == 0:
            # Excursion beyond the home view, slow enough that a following camera keeps up.
            ang = _EXCURSION_ANGLES[int(rng.integers(len(_EXCURSION_ANGLES)))]
            target = _point(rng, 0.050, 0.056, angle=ang, angle_jitter=0.12)
            b.sweep(rng, target, speed=float(rng.uniform(0.010, 0.016)))
            b.add("dwell", float(rng.uniform(1.5, 3.0)))
            b.dissect(rng, float(rng.uniform(1.5, 3.0)))
            b.sweep(rng, _point(rng, 0.0, 0.02), speed=float(rng.uniform(0.012, 0.02)))
        else:
            b.sweep(rng, _point(rng, 0.01, 0.035), speed=float(rng.uniform(0.008, 0.02)))
            b.add("dwell", float(rng.uniform(0.8, 2.5)))
            if rng.random() < 0.6:
                b.dissect(rng, float(rng.uniform(1.5, 4.0)))
            if k % 4 == 1:
                b.jump(rng, _point(rng, 0.0, 0.03))
                b.add("dwell", float(rng.uniform(0.8, 1.5)))
    b.add("dwell", 1.0)
    return b.segments


def _dwell(rng: np.random.Generator, duration: float) -> list[Segment]:
    b = _Builder(_point(rng, 0.0, 0.01))
    b.add("dwell", duration)
    return b.segments


def _jumps(rng: np.random.Generator, min_duration: float) -> list[Segment]:
    b = _Builder(_point(rng, 0.0, 0.01))
    b.add("dwell", 2.0)
    while b.t < min_duration:
        cur = np.array(b.p[:2])
        for _ in range(50):  # jumps of at least 20 mm
            tgt = _point(rng, 0.005, 0.035)
            if np.linalg.norm(np.array(tgt[:2]) - cur) > 0.02:
                break
        b.jump(rng, tgt)
        b.add("dwell", float(rng.uniform(2.0, 4.0)))
    return b.segments


def _dissect(rng: np.random.Generator, min_duration: float) -> list[Segment]:
    b = _Builder(_point(rng, 0.0, 0.01))
    b.add("dwell", 1.0)
    while b.t < min_duration:
        b.dissect(rng, float(rng.uniform(2.0, 5.0)))
        b.add("dwell", float(rng.uniform(0.5, 1.5)))
        b.sweep(rng, _point(rng, 0.0, 0.015), speed=0.006)
    return b.segments


def make_scenario(name: str, seed: int, anchor_xyz: Sequence[float], surface_height: SurfaceFn | None = None,
                  duration: float | None = None) -> Scenario:
    """Build a named scenario.

    ``anchor_xyz``: where the home camera axis meets the tissue (the world computes
    it); ``duration``: minimum length in seconds (defaults: sweep 75 s, others 60 s).
    """
    rng = np.random.default_rng([int(seed), sum(map(ord, name))])
    if name == "sweep":
        segs = _sweep(rng, 75.0 if duration is None else duration)
    elif name == "dwell":
        segs = _dwell(rng, 60.0 if duration is None else duration)
    elif name == "jumps":
        segs = _jumps(rng, 60.0 if duration is None else duration)
    elif name == "dissect":
        segs = _dissect(rng, 60.0 if duration is None else duration)
    elif name == "spread":
        segs = _spread(+1.0, 60.0 if duration is None else duration)
    else:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return Scenario(name, int(seed), np.asarray(anchor_xyz, dtype=float), segs, surface_height)


def _spread(side: float, min_duration: float) -> list[Segment]:
    """One of two instruments that move apart and together along world y (each toward its own
    port: the primary's is at +y, the second's at -y), 20 mm to 110 mm apart: wider than the
    home view's ~94 mm, so neither following one tool nor centring their midpoint keeps both
    in view at the widest; a working-distance change does. 8 s each way, 2 s pauses."""
    b = _Builder((0.0, side * 0.010, 0.005))
    b.add("dwell", 2.0)
    while b.t < min_duration:
        for half in (0.055, 0.010):
            b.add("sweep", 8.0, (0.0, side * half, 0.005))
            b.add("dwell", 2.0)
    return b.segments


def second_tool_scenario(name: str, seed: int, anchor_xyz: Sequence[float], surface_height: SurfaceFn | None = None,
                         duration: float | None = None) -> Scenario | None:
    """The second instrument's path of a two-instrument scenario ("spread"), else None."""
    if name not in TWO_INSTRUMENT_SCENARIOS:
        return None
    return Scenario(name, int(seed), np.asarray(anchor_xyz, dtype=float),
                    _spread(-1.0, 60.0 if duration is None else duration), surface_height)
