"""Strategy knowledge base (Section III-D): per cluster prototype, type, name, direction.

Directional labels d_i in {-1, 0, +1}^3 come from the event's action descriptor
(Delta u, Delta v, Delta z): Delta u, Delta v are the *background* image motion at
the centre (working px) and Delta z the change of working distance, so the camera
command is the opposite sign (a view moving right drags the background left; an
advance shortens z): d = -sign(Delta) outside the deadbands (|Delta u|, |Delta v| <
``du_deadband_px`` / ``dv_deadband_px``; |Delta z| < ``dz_deadband_m`` when z is the
metric parallax depth, ``dz_deadband_rel`` when it is the relative image cue).

Names come from deterministic rules on the cluster (in this order):
  contamination dominant                       -> contamination_withdrawal
  visibility dominant                          -> visibility_mild_retreat
  direction prototype (0, 0, 0)                -> stable_hold
  lateral 0, dz = +1 / -1                      -> depth_approach / depth_withdrawal
  lateral != 0 and dz != 0                     -> global_workspace_transition (dz = -1 and a
                                                 large lateral motion) else local_workspace_shift
  both lateral components != 0                 -> yaw_pitch_reframing (large) / small_recentering
  one lateral component                        -> horizontal / vertical_tracking (large) /
                                                 small_recentering (median |(Du, Dv)| < small_motion_px)
roll_leveling has no rule: x_k carries no roll descriptor (docs/mining.md).
A name used by several clusters gets a suffix (#2, #3) so every strategy id is unique.
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lapcam_nodes.core.predictor.checkpoint import kb_hash
from offline.events.representation import FEATURE_NAMES
from offline.provenance import git_commit as _git_commit

from .params import KnowledgeBaseParams

__all__ = ["camera_action", "direction_labels", "build_knowledge_base", "name_cluster", "save_knowledge_base",
           "load_knowledge_base", "git_commit", "kb_hash"]

_IU, _IV, _IZ = (FEATURE_NAMES.index(n) for n in ("delta_u", "delta_v", "delta_z"))


def camera_action(x_raw: np.ndarray, metric_depth: np.ndarray, p: KnowledgeBaseParams,
                  pan: np.ndarray | None = None, axial: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(a, band), both M x 3: the camera's motion per axis over the event in the camera-command
    sign (+u view right, +v down, +z advance) and the deadband it is a move outside of.

    From x_k's action block (the image's background motion, Delta u / Delta v in working px, a
    view moving right drags it left; the working distance Delta z, which an advance shortens),
    except where an event has the camera's own motion and ``p`` takes it: ``pan`` (M x 2, rad;
    NaN: unknown; `EventTable.pan`) for u and v with ``lateral_source == "pan"`` (deadband
    ``pan_deadband_deg``), ``axial`` (M, m; `EventTable.axial`) for z with ``dz_source ==
    "axial"`` (deadband ``dz_deadband_m``)."""
    if p.lateral_source not in ("pan", "image"):
        raise ValueError(f"kb.lateral_source must be 'pan' or 'image', not {p.lateral_source!r}")
    if p.dz_source not in ("axial", "depth"):
        raise ValueError(f"kb.dz_source must be 'axial' or 'depth', not {p.dz_source!r}")
    x_raw = np.asarray(x_raw, float)
    a = -x_raw[:, [_IU, _IV, _IZ]]
    band = np.empty_like(a)
    band[:, 0], band[:, 1] = p.du_deadband_px, p.dv_deadband_px
    band[:, 2] = np.where(np.asarray(metric_depth, bool), p.dz_deadband_m, p.dz_deadband_rel)
    if p.lateral_source == "pan" and pan is not None and len(pan):
        known = np.isfinite(np.asarray(pan, float)).all(axis=1)
        a[known, :2] = np.asarray(pan, float)[known]
        band[known, :2] = np.radians(p.pan_deadband_deg)
    if p.dz_source == "axial" and axial is not None and len(axial):
        known = np.isfinite(np.asarray(axial, float))
        a[known, 2] = np.asarray(axial, float)[known]
        band[known, 2] = p.dz_deadband_m
    return a, band


def direction_labels(x_raw: np.ndarray, metric_depth: np.ndarray, p: KnowledgeBaseParams,
                     pan: np.ndarray | None = None, axial: np.ndarray | None = None) -> np.ndarray:
    """M x 3 int labels in {-1, 0, 1}: the sign of `camera_action` outside its deadband."""
    a, band = camera_action(x_raw, metric_depth, p, pan, axial)
    return np.where(np.abs(a) >= band, np.sign(a), 0).astype(int)


def _mode(v: np.ndarray) -> int:
    c = Counter(int(a) for a in v)
    return max(c.items(), key=lambda kv: (kv[1], -abs(kv[0])))[0] if c else 0


def name_cluster(dominant_type: str, type_share: dict[str, float], direction: Sequence[int],
                 lateral_px: float, p: KnowledgeBaseParams) -> str:
    du, dv, dz = (int(a) for a in direction)
    if dominant_type == "contamination":
        return "contamination_withdrawal"
    if dominant_type == "visibility":
        return "visibility_mild_retreat"
    lat = (du != 0) + (dv != 0)
    if lat == 0 and dz == 0:
        return "stable_hold"
    if lat == 0:
        return "depth_approach" if dz > 0 else "depth_withdrawal"
    large = lateral_px >= p.small_motion_px
    if dz != 0:
        return "global_workspace_transition" if (dz < 0 and large) else "local_workspace_shift"
    if lat == 2:
        return "yaw_pitch_reframing" if large else "small_recentering"
    if not large:
        return "small_recentering"
    return "horizontal_tracking" if du != 0 else "vertical_tracking"


def build_knowledge_base(labels: np.ndarray, x_norm: np.ndarray, mask: np.ndarray, x_raw: np.ndarray,
                         types: Sequence[str], directions: np.ndarray, n_clusters: int, p: KnowledgeBaseParams,
                         provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    labels = np.asarray(labels)
    types = np.asarray(types)
    strategies = []
    used: Counter = Counter()
    for k in range(int(n_clusters)):
        sel = labels == k
        n = int(sel.sum())
        entry: dict[str, Any] = {"id": k, "cluster": f"C{k + 1}", "size": n}
        if n == 0:
            entry.update(name="empty", dominant_type=None, type_share={}, prototype={}, direction=[0, 0, 0])
            strategies.append(entry)
            continue
        tc = Counter(types[sel].tolist())
        dom = max(tc.items(), key=lambda kv: (kv[1], kv[0]))[0]
        share = {t: round(c / n, 3) for t, c in tc.most_common()}
        proto = {}
        raw_med = {}
        for j, fname in enumerate(FEATURE_NAMES):
            v = mask[sel, j]
            if v.any():
                proto[fname] = round(float(np.median(x_norm[sel][v, j])), 4)
                raw_med[fname] = float(np.median(x_raw[sel][v, j]))
        dirs = directions[sel]
        dproto = [_mode(dirs[:, c]) for c in range(3)]
        lateral = float(np.median(np.hypot(x_raw[sel, _IU], x_raw[sel, _IV])))
        name = name_cluster(dom, share, dproto, lateral, p)
        used[name] += 1
        uname = name if used[name] == 1 else f"{name}#{used[name]}"
        dir_share = Counter(tuple(int(a) for a in r) for r in dirs)
        entry.update(
            name=uname, base_name=name, dominant_type=dom, type_share=share,
            direction=dproto,
            direction_share={",".join(map(str, kk)): round(v / n, 3) for kk, v in dir_share.most_common(5)},
            action_median={"delta_u_px": round(raw_med.get("delta_u", 0.0), 2),
                           "delta_v_px": round(raw_med.get("delta_v", 0.0), 2),
                           "delta_z": round(raw_med.get("delta_z", 0.0), 5),
                           "lateral_px": round(lateral, 2)},
            duration_median_s=round(raw_med.get("duration", 0.0), 3),
            prototype=proto)
        strategies.append(entry)
    kb = {"format": "lapcam-strategy-kb/1", "n_clusters": int(n_clusters), "strategies": strategies,
          "direction_convention": "camera command: +u view right, +v view down, +z advance; "
                                  "d = -sign(Delta) outside the deadbands",
          "deadbands": {"du_px": p.du_deadband_px, "dv_px": p.dv_deadband_px, "dz_m": p.dz_deadband_m,
                        "dz_rel": p.dz_deadband_rel}}
    if provenance:
        kb["provenance"] = provenance
    return kb


def git_commit() -> str:
    """The code version of a knowledge base: HEAD, '+dirty' with uncommitted changes under offline/."""
    return _git_commit("offline")


def save_knowledge_base(kb: dict[str, Any], path: str | Path) -> None:
    """JSON, or YAML when the suffix says so (both readable by a person)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix in (".yaml", ".yml"):
        import yaml

        path.write_text(yaml.safe_dump(kb, sort_keys=False, width=110))
    else:
        path.write_text(json.dumps(kb, indent=1))


def load_knowledge_base(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.suffix in (".yaml", ".yml"):
        import yaml

        return yaml.safe_load(path.read_text())
    return json.loads(path.read_text())
