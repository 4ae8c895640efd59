"""Procedural textures for the simulated abdomen (tissue, abdominal wall, background).

Why procedural: no binaries in the repository, any resolution, and a seed gives the
same pixels on every machine. Images are cached as PNG under the system temp dir
(``$TMPDIR/lapcam_sim_cache``) keyed by a hash of every parameter, so a second world
(or a second process) reuses them; writes are atomic so concurrent builders are safe.

Colour conventions (RGB, 0..1), so that the tool tracker can be tuned: tissue is
saturated red/pink/brown/yellow; vessels are saturated dark red and purple; the
instrument (sim/world.py) is unsaturated black/grey, which no tissue colour is.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

CACHE_VERSION = 5

# Tissue classes: label -> base colour (RGB 0..1). Label 0 is the background peritoneum.
TISSUE_COLOURS: dict[int, tuple[float, float, float]] = {
    0: (0.78, 0.36, 0.33),   # peritoneum / mesentery: pink-red
    1: (0.93, 0.60, 0.54),   # bowel: light pink, folded
    2: (0.50, 0.12, 0.10),   # liver-like: dark red-brown, smooth
    3: (0.90, 0.74, 0.45),   # fat: yellowish
    4: (0.72, 0.24, 0.24),   # stomach / muscle: red
}
ARTERY_COLOUR = (0.50, 0.04, 0.07)
VEIN_COLOUR = (0.36, 0.12, 0.30)


def cache_dir() -> Path:
    """Directory for generated assets (created on demand)."""
    d = Path(os.environ.get("LAPCAM_SIM_CACHE", Path(tempfile.gettempdir()) / "lapcam_sim_cache"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def cache_key(**params: object) -> str:
    """Stable short hash of JSON-able parameters (plus the cache version)."""
    blob = json.dumps({"v": CACHE_VERSION, **params}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def cached_png(name: str, key: str, make: Callable[[], np.ndarray]) -> Path:
    """Return the path of ``<name>_<key>.png``, generating the RGB uint8 image if absent."""
    path = cache_dir() / f"{name}_{key}.png"
    if not path.exists():
        rgb = make()
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
        if not ok:
            raise RuntimeError(f"could not encode {path}")
        atomic_write_bytes(path, buf.tobytes())
    return path


# --------------------------------------------------------------------------- noise
def value_noise(shape: tuple[int, int], cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth noise in [0, 1]: a random (cells x cells) grid upsampled bicubically."""
    g = rng.random((cells + 1, cells + 1)).astype(np.float32)
    return np.clip(cv2.resize(g, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC), 0.0, 1.0)


def fbm(shape: tuple[int, int], rng: np.random.Generator, base_cells: int = 4, octaves: int = 6,
        gain: float = 0.5) -> np.ndarray:
    """Fractal (multi-octave) value noise, zero mean, roughly unit amplitude."""
    out = np.zeros(shape, np.float32)
    amp, total, cells = 1.0, 0.0, base_cells
    for _ in range(octaves):
        cells = min(cells, max(shape) // 2)
        out += amp * (value_noise(shape, cells, rng) - 0.5)
        total += amp
        amp *= gain
        cells *= 2
    return out / total * 2.0


# --------------------------------------------------------------------------- vessels
def _vessel_tree(img: np.ndarray, rng: np.random.Generator, start: np.ndarray, heading: float,
                 width: float, colour: np.ndarray, depth: int, px_per_m: float) -> None:
    """Draw one branching vessel as a wandering polyline that thins and forks."""
    n_steps = int(rng.integers(25, 60))
    step = 0.0025 * px_per_m  # 2.5 mm per step
    pts = [start.copy()]
    p, h = start.copy(), heading
    for _ in range(n_steps):
        h += rng.normal(0.0, 0.22)
        p = p + step * np.array([np.cos(h), np.sin(h)])
        pts.append(p.copy())
    arr = np.array(pts)
    # Draw in pieces so the width tapers along the vessel.
    k = max(2, len(arr) // 6)
    for i in range(0, len(arr) - 1, k):
        seg = arr[i:i + k + 1]
        w = max(1, int(round(width * (1.0 - 0.6 * i / len(arr)))))
        cv2.polylines(img, [np.round(seg * 16).astype(np.int32)], False, colour.tolist(), w,
                      lineType=cv2.LINE_AA, shift=4)
    if depth > 0 and width > 1.5:
        for _ in range(int(rng.integers(1, 3))):
            j = int(rng.integers(len(arr) // 4, len(arr) - 1))
            side = rng.choice([-1.0, 1.0])
            hj = np.arctan2(*(arr[j + 1] - arr[j])[::-1]) + side * rng.uniform(0.5, 1.1)
            _vessel_tree(img, rng, arr[j], hj, width * rng.uniform(0.5, 0.75), colour, depth - 1, px_per_m)


def vessel_layer(size: int, extent_m: float, rng: np.random.Generator, n_trees: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """(colour image float32 HxWx3, alpha HxW) of branching arteries and veins."""
    px_per_m = size / extent_m
    col = np.zeros((size, size, 3), np.float32)
    alpha = np.zeros((size, size), np.float32)
    for i in range(n_trees):
        c = np.array(ARTERY_COLOUR if i % 3 else VEIN_COLOUR, np.float32)
        layer = np.zeros((size, size), np.float32)
        start = rng.uniform(0.05, 0.95, 2) * size
        width = rng.uniform(3.0, 8.0) * size / 2048.0  # ~0.6-1.6 mm main vessels
        _vessel_tree(layer, rng, start, rng.uniform(0, 2 * np.pi), max(width, 1.0), np.array([1.0]),
                     depth=3, px_per_m=px_per_m)
        layer = cv2.GaussianBlur(layer, (0, 0), 0.8) * rng.uniform(0.55, 0.85)
        upd = layer > alpha
        col[upd] = c
        alpha = np.maximum(alpha, layer)
    return col, np.clip(alpha, 0.0, 1.0)


# --------------------------------------------------------------------------- tissue
def tissue_texture(labels_w: np.ndarray, crease: np.ndarray, seed: int, extent_m: float) -> np.ndarray:
    """RGB uint8 tissue texture.

    ``labels_w``: (K, H, W) soft weights of each tissue class (sum 1 per texel), in
    texture layout (row 0 = far edge, see sim/world.py); ``crease``: (H, W) 0..1,
    darkened folds between organs. Adds organ-specific patterns, mottling, vessels
    and glistening speckles.
    """
    rng = np.random.default_rng(seed)
    k, h, w = labels_w.shape
    base = np.zeros((h, w, 3), np.float32)
    for lab in range(k):
        base += labels_w[lab][..., None] * np.array(TISSUE_COLOURS.get(lab, TISSUE_COLOURS[0]), np.float32)

    # Bowel folds: wavy stripes modulated by noise (only where bowel).
    if k > 1:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32) / max(h, w)
        warp = fbm((h, w), rng, base_cells=6, octaves=4) * 6.0
        folds = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * 14.0 + yy * 9.0) + warp)
        base *= (1.0 - 0.30 * labels_w[1] * folds ** 3)[..., None]

    # Mottling: low-frequency brightness and hue variation, fine grain.
    bright = 1.0 + 0.16 * fbm((h, w), rng, base_cells=5, octaves=7)
    hue = 0.06 * fbm((h, w), rng, base_cells=8, octaves=4)
    base *= bright[..., None]
    base[..., 1] *= 1.0 + hue
    base[..., 2] *= 1.0 + 0.5 * hue
    blotch = fbm((h, w), rng, base_cells=max(8, w // 48), octaves=3)
    grain = fbm((h, w), rng, base_cells=max(8, w // 12), octaves=2)
    base *= (1.0 + 0.10 * blotch + 0.07 * grain)[..., None]

    # Creases between organs: dark, slightly purple.
    base *= (1.0 - 0.55 * crease)[..., None]
    base[..., 2] += 0.04 * crease

    # Vessels (fewer on fat, none drawn on liver would look odd: keep everywhere).
    vcol, valpha = vessel_layer(w, extent_m, rng)
    base = base * (1 - valpha[..., None]) + vcol * valpha[..., None]

    # Glistening speckles (wet tissue): tiny bright dots, sparse, pinkish white.
    spots = (rng.random((h, w)) > 0.99985).astype(np.float32)
    spots = cv2.GaussianBlur(spots, (0, 0), 1.2)
    spots = np.clip(spots / max(spots.max(), 1e-6), 0, 1) * 0.5
    base = base * (1 - spots[..., None]) + np.array([1.0, 0.88, 0.86], np.float32) * spots[..., None]

    # Micro-texture of the mucosa (~1 mm pits and ridges). Real tissue is never smooth
    # at the camera's scale; without it, large smooth organ areas read as a lens smudge
    # to the contamination detector. Own generator, so the layout above is unchanged.
    micro = fbm((h, w), np.random.default_rng(seed + 7919), base_cells=max(8, w // 5), octaves=2)
    base *= (1.0 + 0.12 * micro)[..., None]

    return np.clip(base * 255.0, 0, 255).astype(np.uint8)


def plain_texture(size: int, colour: tuple[float, float, float], seed: int, amount: float = 0.12) -> np.ndarray:
    """Mottled single-colour texture (abdominal wall, far background)."""
    rng = np.random.default_rng(seed)
    n = 1.0 + amount * fbm((size, size), rng, base_cells=4, octaves=5)
    img = np.array(colour, np.float32)[None, None, :] * n[..., None]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)
