"""One camera frame of a procedure: the rendered view with the image-space effects on top.

Why in image space and in this order: pybullet renders rigid geometry only, so tissue
deformation, smoke, lens contamination and the scope-out fade are painted onto the
rendered image (sim/effects.py). Deformation warps the scene under the instrument and
must come first; smoke lies between the lens and the scene; a splatter sits on the lens
itself; the fade is the scope leaving the abdomen, in front of everything.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from sim.effects import LensContamination, SmokeEffect, deform_tissue, extraction_fade, smoothstep
from sim.procedures.script import ProcedureScript
from sim.procedures.toolpath import Interaction


def apply_deformation(img: np.ndarray, mask: np.ndarray, ia: Interaction, T: np.ndarray, cam: Any) -> np.ndarray:
    """Project one contact into the image and warp the tissue around it.

    The dimple radius and the pull displacement are world lengths projected with the true
    camera pose ``T``, so the near-tool image motion agrees with the tool's own motion.
    """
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


def scope_out_fade(mode: str, lambda_clean: float, lam: float) -> float:
    """0..1 darkening while the expert has the scope out for cleaning (expert modes ``c_*``).

    It follows the last 0.05 of penetration ratio before the cleaning position, so the view
    goes dark as the lens leaves the abdomen and comes back as it re-enters.
    """
    if not mode.startswith("c_"):
        return 0.0
    lo = lambda_clean - 0.05
    return 1.0 if mode == "c_clean" else float(smoothstep((lam - lo) / 0.05))


def compose_frame(world: Any, script: ProcedureScript, second_present: bool, T: np.ndarray, cam: Any,
                  smoke: SmokeEffect, lens: LensContamination, fade: float, t: float) -> np.ndarray:
    """Render the view at ``t`` and apply deformation, smoke, lens contamination and fade."""
    img, _, mask = world.render_with_labels()
    for path in (script.primary, script.secondary):
        if path is script.secondary and not second_present:
            continue
        ia = path.interaction(t)
        if ia is not None:
            img = apply_deformation(img, mask, ia, T, cam)
    img = smoke.apply(img, t)
    img = lens.apply(img, t)
    return extraction_fade(img, fade)
