"""``python -m sim.world``: render/step timings (``--bench``) and a picture of the view (``--snapshot``).

Why a CLI: render speed decides the real-time factor of every simulated run, so it is worth
measuring on the machine at hand before a long job (figures in benchmarks/, not here).
"""
from __future__ import annotations

import argparse
import time
from typing import Sequence

import numpy as np

from sim.world.config import WorldConfig
from sim.world.simworld import SimWorld


def bench(n_render: int = 20, n_step: int = 2000, cfg: WorldConfig | None = None) -> dict[str, float]:
    """Timings on this machine: build, render fps at 640x480 and 320x240, step and truth cost."""
    t0 = time.perf_counter()
    w = SimWorld(cfg or WorldConfig())
    out = {"build_s": time.perf_counter() - t0}
    try:
        for (wd, ht) in ((640, 480), (320, 240)):
            cam = w.camera.scaled(wd, ht)
            w.render(cam)
            t0 = time.perf_counter()
            for _ in range(n_render):
                w.step(1 / 30, np.zeros(7))
                w.render(cam)
            out[f"render_fps_{wd}x{ht}"] = n_render / (time.perf_counter() - t0)
        qd = np.full(7, 0.01)
        t0 = time.perf_counter()
        for i in range(n_step):
            w.step(0.002, qd if i % 2 else -qd)
        out["step_us"] = (time.perf_counter() - t0) / n_step * 1e6
        t0 = time.perf_counter()
        for _ in range(200):
            w.truth()
        out["truth_us"] = (time.perf_counter() - t0) / 200 * 1e6
    finally:
        w.close()
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m sim.world", description="lapcam pybullet world")
    ap.add_argument("--bench", action="store_true", help="print render/step timings")
    ap.add_argument("--snapshot", metavar="PNG", help="write the view at --time to a PNG")
    ap.add_argument("--time", type=float, default=0.0)
    ap.add_argument("--scenario", default="sweep")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--view-angle", type=float, default=0.0)
    a = ap.parse_args(argv)
    angle = {"view_angle_deg": a.view_angle} if a.view_angle else {}
    cfg = WorldConfig.from_yaml(scenario=a.scenario, seed=a.seed, **angle)
    if a.bench:
        for k, v in bench(cfg=cfg).items():
            print(f"{k:>22s}: {v:9.2f}")
    if a.snapshot:
        import cv2

        with SimWorld(cfg) as w:
            w.step(a.time)
            img = w.render()
            tr = w.truth()
            cv2.imwrite(a.snapshot, img[:, :, ::-1])
            print(f"t={tr.t:.2f} tip_uv={tr.tip_uv.round(1)} in_view={tr.tip_in_view} depth={tr.tip_depth:.4f} "
                  f"rcm_err={tr.rcm_error_mm:.3f} mm lambda={tr.lambda_ratio:.4f} phase={tr.phase}")
