"""The truth sidecar ``<bag>/truth.json``: what happened in a procedure, for evaluation only.

Why beside the bag and never in it: the bag must hold only what a real recording holds,
so the event parser and the miner see what they would see on real data; evaluation reads
the scripted events, the expert's strategies and the per-frame truth from here (format in
docs/procedures.md). Numbers are rounded so the file stays small; NaN becomes null (JSON).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.expert import ExpertOperator, ExpertParams, strategy_intervals
from sim.procedures.config import ProcedureConfig
from sim.procedures.labels import depth_events, event_responses
from sim.procedures.script import ProcedureScript

FORMAT = "lapcam-procedure-truth/1"


@dataclass
class FrameLog:
    """Ground truth at each camera frame, collected while the procedure runs."""

    t: list[float] = field(default_factory=list)
    z: list[float] = field(default_factory=list)       # working distance (m)
    lam: list[float] = field(default_factory=list)     # penetration ratio
    roll: list[float] = field(default_factory=list)    # horizon roll from home (degrees)
    uv1: list[list[float]] = field(default_factory=list)
    in1: list[bool] = field(default_factory=list)
    uv2: list[list[float]] = field(default_factory=list)
    in2: list[bool] = field(default_factory=list)
    smoke: list[float] = field(default_factory=list)
    cont: list[float] = field(default_factory=list)    # lens contamination coverage
    fade: list[float] = field(default_factory=list)    # scope-out fade
    cam: list[list[float]] = field(default_factory=list)

    def add(self, t: float, z: float, lam: float, roll: float, tr: Any, smoke: float, cont: float, fade: float,
            T: np.ndarray) -> None:
        """One frame; ``tr`` is the world's Truth at ``t``, ``T`` the camera pose."""
        self.t.append(t)
        self.z.append(z)
        self.lam.append(lam)
        self.roll.append(roll)
        self.uv1.append(tr.tip_uv.tolist())
        self.in1.append(bool(tr.tip_in_view))
        self.uv2.append(tr.second_tip_uv.tolist() if tr.second_tip_uv is not None else [math.nan] * 2)
        self.in2.append(bool(tr.second_tip_in_view))
        self.smoke.append(smoke)
        self.cont.append(cont)
        self.fade.append(fade)
        self.cam.append(T[:3, 3].tolist())


def _round_list(a: Any, nd: int) -> list:
    return np.round(np.asarray(a, float), nd).tolist()


def _nan_to_none(o: Any) -> Any:
    if isinstance(o, float):
        return None if not math.isfinite(o) else o
    if isinstance(o, dict):
        return {k: _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_nan_to_none(v) for v in o]
    return o


def scripted_events(script: ProcedureScript, duration: float) -> list[dict]:
    """Interactions, smoke puffs and lens splatters as the script placed them (unsorted)."""
    events: list[dict] = []
    for path in (script.primary, script.secondary):
        events += path.interaction_intervals()
    for p in script.puffs:
        ts, te = p.interval()
        events.append({"type": "visibility", "subtype": p.subtype, "t_s": round(ts, 3),
                       "t_e": round(min(te, duration), 3), "peak_density": round(p.peak, 3)})
    for s in script.splatters:
        events.append({"type": "contamination", "subtype": s.kind, "t_s": round(s.t_on, 3),
                       "t_e": round(s.t_clean if s.t_clean is not None else duration, 3),
                       "cleaned": s.t_clean is not None, "coverage": round(s.coverage, 3)})
    return events


def build_truth(seed: int, cfg: ProcedureConfig, script: ProcedureScript, log: FrameLog, expert: ExpertOperator,
                ep: ExpertParams, k_f: Any, s_u: float, tissue_seed: int, K: np.ndarray, wall0: float) -> dict:
    """The sidecar of a finished run (``wall0``: its perf_counter start, for summary.wall_s)."""
    ft = np.array(log.t)
    zt = np.array(log.z, float)
    events = scripted_events(script, cfg.duration)
    events += depth_events(ft, zt)
    events.sort(key=lambda e: (e["t_s"], e["type"]))
    strategies = strategy_intervals(expert.log, cfg.duration)
    events = event_responses(events, strategies)
    in1 = np.array(log.in1)
    fade = np.array(log.fade)
    present = np.array([script.primary.present(float(t)) for t in ft])
    usable = present & (fade < 0.5)
    return {
        "format": FORMAT,
        "seed": int(seed),
        "duration": cfg.duration,
        "fps": cfg.fps,
        "control_hz": cfg.control_hz,
        "resolution": [cfg.width, cfg.height],
        "tissue_seed": tissue_seed,
        "camera_K": np.asarray(K).round(6).tolist(),
        "expert": ep.to_dict(),
        "controller": {"mode": "predictor", "source": "expert", "law": "IbvsRcmLaw (the product law: depth row "
                       "and roll row, lapcam_nodes/core/ibvs.py)", "s_u_px": round(s_u, 3), "s_z_mm": round(ep.s_z_mm, 3),
                       "k_f": list(k_f)},
        "events": events,
        "strategies": strategies,
        "expert_stalls": [{"t": round(t, 2), "what": w} for t, w in expert.stalls],
        "tasks": [tk.to_dict() for tk in script.tasks],
        "depth": {"t": _round_list(ft, 3), "z": _round_list(zt, 5)},
        "frames": {
            "t": _round_list(ft, 3),
            "lambda": _round_list(log.lam, 5),
            "roll_deg": _round_list(log.roll, 2),
            "camera_xyz": _round_list(log.cam, 5),
            "primary_uv": _round_list(log.uv1, 2),
            "primary_in_view": [bool(v) for v in in1],
            "secondary_uv": _round_list(log.uv2, 2),
            "secondary_in_view": [bool(v) for v in log.in2],
            "smoke_density": _round_list(log.smoke, 4),
            "contamination_coverage": _round_list(log.cont, 4),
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


def write_truth(bag_dir: Path, truth: dict) -> None:
    (bag_dir / "truth.json").write_text(json.dumps(_nan_to_none(truth), separators=(",", ":")))
