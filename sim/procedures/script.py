"""What happens in a procedure: the task sequence drawn from the seed, both tool paths, the effects.

Why one builder draws everything from one generator: the seed alone must fix the whole
procedure (tasks, their order and lengths, every tool motion, smoke puffs and lens
splatters), and the draws interleave as the tasks are composed, so their order is part
of the format: one more draw anywhere changes everything drawn after it, for every seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.effects import SmokePuff, Splatter
from sim.procedures.config import ProcedureConfig
from sim.procedures.toolpath import PathBuilder, SurfaceFn, ToolPath


@dataclass
class Task:
    """One scripted task; the sidecar's ``tasks`` list, and what the expert frames and how close."""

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
    """Everything the seed fixes before the simulation runs; the runner only plays it."""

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
class ScriptGeometry:
    """Where the script is drawn: the world's home view centre, tissue surface, ports and image axes."""

    anchor: np.ndarray       # (3,) home view centre on the tissue base plane
    surface: SurfaceFn
    port1: np.ndarray
    port2: np.ndarray
    ex: np.ndarray           # (2,) world xy direction of image +u at home
    ey: np.ndarray           # (2,) world xy direction of image +v at home


def _site_in_disk(rng: np.random.Generator, anchor: np.ndarray, r_max: float, near: np.ndarray | None = None,
                  dist: tuple[float, float] | None = None) -> np.ndarray:
    """A work site within ``r_max`` of the anchor (near ``near`` at a distance in ``dist``), so it stays reachable."""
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

    def __init__(self, seed: int, geom: ScriptGeometry) -> None:
        self.rng = np.random.default_rng([int(seed), 4242])
        self.g = geom
        self.site = geom.anchor[:2].copy()
        self.p1 = PathBuilder(self._pt(self.site, 0.004))
        self.p2 = PathBuilder(self._pt(self.site + 0.015 * geom.ey * -1, 0.0), out=True)
        self.tasks: list[Task] = []
        self.puffs: list[SmokePuff] = []
        self.splatters: list[Splatter] = []
        self.n_smoke = 0

    # ---------------------------------------------------------------- helpers
    def hover(self) -> float:
        """Tip height above the tissue while moving (m)."""
        return float(self.rng.uniform(0.003, 0.006))

    def _pt(self, xy: np.ndarray, r: float) -> np.ndarray:
        """A tip point uniformly in the disk of radius ``r`` around ``xy``, at a hover height."""
        a = self.rng.uniform(-math.pi, math.pi)
        rr = r * math.sqrt(self.rng.uniform(0, 1))
        p = np.asarray(xy, float) + rr * np.array([math.cos(a), math.sin(a)])
        return np.array([p[0], p[1], self.hover()])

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
TASKS = tuple(_DURATIONS)   # every task kind ProcedureConfig.tasks accepts


def build_script(seed: int, geom: ScriptGeometry, cfg: ProcedureConfig) -> ProcedureScript:
    """Draw the task sequence of a procedure and build both tool paths and the effects."""
    b = _ScriptBuilder(seed, geom)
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
