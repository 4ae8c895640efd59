"""Camera images of the scene: TinyRenderer through the product's camera model, then the scope's light.

Why TinyRenderer: it runs on the CPU in DIRECT mode (no display, no GPU), one client per
world, and renders with the same K the controller is given (sim/render_camera.py). Its
cost is per pixel of every triangle's bounding box (see meshes.py).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pybullet as pb

from lapcam_nodes.core.camera import CameraModel
from sim import render_camera


def render_raw(cid: int, T: np.ndarray, camera: CameraModel, flags: int) -> tuple[np.ndarray, np.ndarray, Any]:
    """(rgb (H, W, 3) uint8, depth along the optical axis in m, pybullet segmentation) from pose ``T``."""
    fwd = T[:3, 2]
    _, _, rgba, depth, seg = pb.getCameraImage(
        camera.width, camera.height, render_camera.view_matrix(T), render_camera.projection_matrix(camera),
        lightDirection=(-fwd).tolist(), lightColor=[1.0, 0.97, 0.93], lightDistance=1.0, shadow=0,
        lightAmbientCoeff=0.45, lightDiffuseCoeff=0.62, lightSpecularCoeff=0.18,
        renderer=pb.ER_TINY_RENDERER, flags=flags, physicsClientId=cid)
    rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (camera.height, camera.width, 4))[:, :, :3]
    depth_m = render_camera.depth_from_buffer(camera, np.reshape(np.asarray(depth, dtype=np.float32),
                                                                 (camera.height, camera.width)))
    return rgb, depth_m, seg


def endoscope_light(rgb: np.ndarray, depth_m: np.ndarray, camera: CameraModel) -> np.ndarray:
    """The scope's own light: brighter near the lens (inverse-distance-ish) and vignetting.

    pybullet's light is directional (no falloff with distance); an endoscope's light sits at
    the lens, so near tissue is brighter and the image edge darker.
    """
    gain = np.clip((0.08 / np.maximum(depth_m, 1e-3)) ** 0.9, 0.45, 1.3).astype(np.float32)
    v, u = np.ogrid[:camera.height, :camera.width]
    r2 = ((u - camera.cx) / camera.cx) ** 2 + ((v - camera.cy) / camera.cx) ** 2
    gain *= (1.0 - 0.28 * r2).astype(np.float32)
    out = rgb.astype(np.float32) * gain[..., None]
    return np.clip(out, 0, 255).astype(np.uint8)
