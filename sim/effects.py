"""Image-space effects of a simulated laparoscopic recording: smoke, lens contamination,
tissue deformation under an instrument, and the dark view while the scope is out for cleaning.

Why image space: TinyRenderer has no participating media, no lens, and no deformable
meshes; what a camera-handling expert (and the offline event parser) reacts to is the
*appearance*: a grey-white veil that lowers contrast and saturation, blobs fixed on the
lens while the scene moves behind them, and tissue that visibly moves around the tool
tip when it presses or pulls. Each effect is deterministic given its seed, works on
H x W x 3 uint8 RGB frames of any size, and costs a few milliseconds at 320 x 240.

Order per frame (sim/procedures.py): render -> ``deform_tissue`` (scene) -> smoke (between
lens and scene) -> lens contamination (on the lens) -> ``extraction_fade`` (scope out).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from sim import textures

__all__ = ["SmokePuff", "SmokeEffect", "Splatter", "LensContamination", "deform_tissue", "extraction_fade",
           "smoothstep"]


def smoothstep(x: float | np.ndarray) -> float | np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


# =========================================================================== smoke
@dataclass
class SmokePuff:
    """One puff of surgical smoke (electrocautery plume).

    Density envelope: smooth rise over ``rise_s`` to ``peak``, ``hold_s`` at the peak,
    smooth decay over ``decay_s``. Spatially: a plume around ``origin`` (pixel fraction,
    usually the instrument tip at onset) that spreads with time, over a thinner global
    haze, modulated by drifting fractal noise.
    """

    t_on: float
    rise_s: float
    hold_s: float
    decay_s: float
    peak: float                        # 0..1, veil opacity at the densest point
    subtype: str                       # "mild" | "severe"
    origin: tuple[float, float] = (0.5, 0.5)   # (u/W, v/H)
    drift: tuple[float, float] = (0.02, -0.01)  # image fractions per second
    seed: int = 0
    visible_level: float = 0.15        # fraction of peak that bounds the event interval

    @property
    def t_peak(self) -> float:
        return self.t_on + self.rise_s

    @property
    def t_off(self) -> float:
        return self.t_on + self.rise_s + self.hold_s + self.decay_s

    def envelope(self, t: float) -> float:
        """Density factor 0..peak at time t."""
        if t <= self.t_on or t >= self.t_off:
            return 0.0
        if t < self.t_peak:
            return self.peak * float(smoothstep((t - self.t_on) / self.rise_s))
        t2 = self.t_peak + self.hold_s
        if t < t2:
            return self.peak
        return self.peak * float(1.0 - smoothstep((t - t2) / self.decay_s))

    def interval(self) -> tuple[float, float]:
        """(t_s, t_e): where the envelope is at least ``visible_level`` of its peak (analytic)."""
        # smoothstep(x) = L  <=>  x = 0.5 - sin(asin(1 - 2L) / 3)
        x = 0.5 - math.sin(math.asin(1.0 - 2.0 * self.visible_level) / 3.0)
        t_s = self.t_on + x * self.rise_s
        t_e = self.t_peak + self.hold_s + (1.0 - x) * self.decay_s
        return t_s, t_e


class SmokeEffect:
    """All smoke puffs of a procedure; ``apply(img, t)`` veils a frame."""

    VEIL_RGB = np.array([226.0, 224.0, 220.0], np.float32)

    def __init__(self, puffs: Sequence[SmokePuff], width: int, height: int) -> None:
        self.puffs = list(puffs)
        self.w, self.h = int(width), int(height)
        self._noise: dict[int, np.ndarray] = {}
        v, u = np.mgrid[0:self.h, 0:self.w].astype(np.float32)
        self._u, self._v = u / self.w, v / self.h
        r2 = ((u - self.w / 2) / (self.w / 2)) ** 2 + ((v - self.h / 2) / (self.w / 2)) ** 2
        self._light = (1.0 - 0.22 * r2).astype(np.float32)  # the veil is lit by the scope's light

    def _noise_for(self, k: int) -> np.ndarray:
        """Fractal noise twice the frame size (so it can drift), 0..1."""
        if k not in self._noise:
            p = self.puffs[k]
            rng = np.random.default_rng([int(p.seed), 2903, k])
            n = textures.fbm((2 * self.h, 2 * self.w), rng, base_cells=3, octaves=4, gain=0.55)
            self._noise[k] = np.clip(0.5 + 0.6 * n, 0.0, 1.0).astype(np.float32)
        return self._noise[k]

    def density(self, t: float) -> float:
        """Combined envelope (0..1) at time t: what an observer perceives as 'how smoky'."""
        keep = 1.0
        for p in self.puffs:
            keep *= 1.0 - p.envelope(t)
        return 1.0 - keep

    def field(self, t: float) -> np.ndarray | None:
        """(H, W) float32 veil opacity at time t, None when there is no smoke."""
        keep = None
        for k, p in enumerate(self.puffs):
            a = p.envelope(t)
            if a <= 1e-4:
                continue
            age = max(t - p.t_on, 0.0)
            n = self._noise_for(k)
            ox = int(round((0.25 + p.drift[0] * age) * self.w)) % self.w
            oy = int(round((0.25 + p.drift[1] * age) * self.h)) % self.h
            win = n[oy:oy + self.h, ox:ox + self.w]
            # The plume spreads from the origin; after ~3 s it fills the view.
            sig = 0.22 + 0.30 * min(age / 3.0, 1.0)
            d2 = (self._u - p.origin[0]) ** 2 + ((self._v - p.origin[1]) * self.h / self.w) ** 2
            plume = np.exp(-d2 / (2.0 * sig * sig))
            local = (0.45 + 0.55 * plume) * (0.55 + 0.9 * win)
            d = np.clip(a * local, 0.0, 0.97)
            keep = (1.0 - d) if keep is None else keep * (1.0 - d)
        return None if keep is None else (1.0 - keep).astype(np.float32)

    def apply(self, img: np.ndarray, t: float) -> np.ndarray:
        D = self.field(t)
        if D is None:
            return img
        f = img.astype(np.float32)
        dens = float(D.mean())
        # Scattering blurs the scene behind the smoke.
        blur = cv2.GaussianBlur(f, (0, 0), 0.8 + 4.0 * dens)
        mb = np.clip(1.5 * D, 0.0, 1.0)[..., None]
        f = f * (1.0 - mb) + blur * mb
        # Desaturate toward the grey level (smoke scatters all colours alike).
        grey = f @ np.array([0.299, 0.587, 0.114], np.float32)
        ds = (0.6 * D)[..., None]
        f = f * (1.0 - ds) + grey[..., None] * ds
        veil = self.VEIL_RGB[None, None, :] * self._light[..., None]
        Dv = D[..., None]
        out = f * (1.0 - Dv) + veil * Dv
        return np.clip(out, 0, 255).astype(np.uint8)


# =========================================================================== lens contamination
@dataclass
class Splatter:
    """Blood or fat on the lens: appears at ``t_on``, stays fixed in image space until cleaned."""

    t_on: float
    kind: str                          # "blood" | "fat"
    coverage: float                    # target fraction of the image covered (0.1..0.4)
    seed: int = 0
    t_clean: float | None = None       # set by the cleaning (closed loop: the expert's withdrawal)
    centre: tuple[float, float] | None = None  # (u/W, v/H) of the main blob; None: random

    def active(self, t: float) -> bool:
        return t >= self.t_on and (self.t_clean is None or t < self.t_clean)


class LensContamination:
    """Soft-edged opaque-ish blobs on the lens; ``clean(t)`` wipes all active ones."""

    BLOOD_RGB = np.array([118.0, 14.0, 16.0], np.float32)
    FAT_RGB = np.array([228.0, 198.0, 118.0], np.float32)

    def __init__(self, splatters: Sequence[Splatter], width: int, height: int) -> None:
        self.splatters = list(splatters)
        self.w, self.h = int(width), int(height)
        self._layers: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def active(self, t: float) -> list[Splatter]:
        return [s for s in self.splatters if s.active(t)]

    def any_active(self, t: float) -> bool:
        return any(s.active(t) for s in self.splatters)

    def clean(self, t: float) -> int:
        """The lens is wiped at time t: every active splatter ends. Returns how many."""
        n = 0
        for s in self.splatters:
            if s.active(t):
                s.t_clean = float(t)
                n += 1
        return n

    def layer(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(alpha (H, W) float32 0..1, colour (H, W, 3) float32) of splatter k (cached)."""
        if k in self._layers:
            return self._layers[k]
        s = self.splatters[k]
        rng = np.random.default_rng([int(s.seed), 4099, k])
        W, H = self.w, self.h
        ss = 2  # draw at 2x for smooth edges
        m = np.zeros((H * ss, W * ss), np.uint8)
        if s.centre is None:
            cu, cv = rng.uniform(0.25, 0.75), rng.uniform(0.25, 0.75)
        else:
            cu, cv = s.centre
        area = s.coverage * W * H * ss * ss
        n_main = int(rng.integers(3, 7))
        r_main = math.sqrt(area / (math.pi * n_main * 0.75))
        for _ in range(n_main):
            du, dv = rng.normal(0.0, 0.6 * r_main, 2)
            ax = r_main * rng.uniform(0.7, 1.3)
            ay = r_main * rng.uniform(0.55, 1.1)
            cv2.ellipse(m, (int(cu * W * ss + du), int(cv * H * ss + dv)), (int(ax), int(ay)),
                        float(rng.uniform(0, 180)), 0, 360, 255, -1, lineType=cv2.LINE_AA)
        for _ in range(int(rng.integers(6, 16))):  # satellite droplets
            ang = rng.uniform(0, 2 * math.pi)
            dist = r_main * rng.uniform(1.4, 3.2)
            rad = max(2, int(r_main * rng.uniform(0.06, 0.22)))
            cv2.circle(m, (int(cu * W * ss + dist * math.cos(ang)), int(cv * H * ss + dist * math.sin(ang))),
                       rad, 255, -1, lineType=cv2.LINE_AA)
        mask = cv2.resize(m.astype(np.float32) / 255.0, (W, H), interpolation=cv2.INTER_AREA)
        edge = max(1.0, 0.012 * W)
        mask = cv2.GaussianBlur(mask, (0, 0), edge)
        mask = np.clip((mask - 0.15) / 0.55, 0.0, 1.0)  # keep a solid core, soft rim
        lf = textures.value_noise((H, W), 5, rng)  # low-frequency thickness variation
        if s.kind == "blood":
            alpha = mask * (0.9 + 0.08 * lf)
            col = self.BLOOD_RGB[None, None, :] * (0.75 + 0.5 * lf)[..., None]
        elif s.kind == "fat":
            alpha = mask * (0.8 + 0.15 * lf)
            col = self.FAT_RGB[None, None, :] * (0.88 + 0.2 * lf)[..., None]
        else:
            raise ValueError(f"unknown splatter kind {s.kind!r} (blood or fat)")
        out = (alpha.astype(np.float32), col.astype(np.float32))
        self._layers[k] = out
        return out

    def coverage_map(self, t: float) -> np.ndarray:
        """(H, W) combined alpha of the splatters active at t (for tests and truth)."""
        keep = np.ones((self.h, self.w), np.float32)
        for k, s in enumerate(self.splatters):
            if s.active(t):
                keep *= 1.0 - self.layer(k)[0]
        return 1.0 - keep

    def apply(self, img: np.ndarray, t: float) -> np.ndarray:
        ks = [k for k, s in enumerate(self.splatters) if s.active(t)]
        if not ks:
            return img
        f = img.astype(np.float32)
        # Through a droplet on the lens the scene is far out of focus; its light still
        # tints the blob a little (so the blob is smooth but not a flat sticker).
        far = cv2.GaussianBlur(f, (0, 0), 0.08 * self.w)
        lum = (far @ np.array([0.299, 0.587, 0.114], np.float32)) / 140.0
        for k in ks:
            a, col = self.layer(k)
            tint = col * np.clip(0.8 + 0.2 * lum, 0.7, 1.1)[..., None]
            inner = far * 0.1 + tint * 0.9
            f = f * (1.0 - a[..., None]) + inner * a[..., None]
        return np.clip(f, 0, 255).astype(np.uint8)


# =========================================================================== deformation
def deform_tissue(img: np.ndarray, instrument_mask: np.ndarray | None, centre_uv: Sequence[float],
                  radius_px: float, amount_px: float, kind: str,
                  direction_uv: Sequence[float] = (0.0, -1.0)) -> np.ndarray:
    """Warp the tissue around a contact point; instrument pixels are kept as rendered.

    ``press``: a dimple; tissue around the contact is drawn toward it (radial field
    amount_px * (r/R) exp(1 - r/R) ... falling off beyond ~3R) and shaded darker on
    the slopes. ``pull``: tenting; tissue near the grasp point moves along
    ``direction_uv`` (unit image vector) by amount_px * exp(-r^2 / 2R^2), lit slightly
    brighter on the stretched top and darker on the flanks. Backward mapping with
    cv2.remap over a bounding box only (a few ms at 320 x 240).
    """
    if amount_px <= 0.05 or radius_px <= 1.0:
        return img
    H, W = img.shape[:2]
    cu, cv = float(centre_uv[0]), float(centre_uv[1])
    R = float(radius_px)
    ext = int(math.ceil(3.5 * R + abs(amount_px)))
    u0, u1 = max(0, int(cu) - ext), min(W, int(cu) + ext + 1)
    v0, v1 = max(0, int(cv) - ext), min(H, int(cv) + ext + 1)
    if u0 >= u1 or v0 >= v1:
        return img
    vv, uu = np.mgrid[v0:v1, u0:u1].astype(np.float32)
    dx, dy = uu - cu, vv - cv
    r = np.sqrt(dx * dx + dy * dy) + 1e-6
    A = float(amount_px)
    if kind == "press":
        g = (r / R) * np.exp(1.0 - r / R)                # 0 at the contact, 1 at r = R, decays outside
        disp = A * g
        mu = uu + disp * dx / r                          # sample from farther out: content moves inward
        mv = vv + disp * dy / r
        # Slopes of the dimple face away from the scope's light: darker ring, darker pit.
        ring = np.clip(np.abs(1.0 - r / R) * np.exp(1.0 - r / R), 0.0, 1.0) * np.exp(-((r / (2.5 * R)) ** 2))
        shade = 1.0 - 0.3 * min(A / R, 1.0) * ring
    elif kind == "pull":
        d = np.asarray(direction_uv, np.float64)
        d = d / (np.linalg.norm(d) + 1e-12)
        G = np.exp(-(r * r) / (2.0 * R * R))
        mu = uu - A * G * d[0]                           # content near the grasp follows the pull
        mv = vv - A * G * d[1]
        along = (dx * d[0] + dy * d[1]) / R
        shade = 1.0 + np.clip(0.6 * A / R, 0.0, 0.25) * G * (0.6 - np.clip(-along, 0.0, 2.0))
    else:
        raise ValueError(f"unknown deformation kind {kind!r} (press or pull)")
    patch = cv2.remap(img, mu.astype(np.float32), mv.astype(np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REFLECT)
    patch = np.clip(patch.astype(np.float32) * shade[..., None], 0, 255).astype(np.uint8)
    out = img.copy()
    if instrument_mask is not None:
        keep = instrument_mask[v0:v1, u0:u1]
        patch[keep] = img[v0:v1, u0:u1][keep]
    out[v0:v1, u0:u1] = patch
    return out


# =========================================================================== scope out for cleaning
def extraction_fade(img: np.ndarray, amount: float, seed: int = 0) -> np.ndarray:
    """The scope is being pulled out / is outside for cleaning: the view fades to a dark blur.

    ``amount`` 0 (inside, normal view) .. 1 (outside: near-black frame with a faint warm
    glow, as an endoscope camera shows inside the cannula / under the drape).
    """
    a = float(np.clip(amount, 0.0, 1.0))
    if a <= 1e-3:
        return img
    f = img.astype(np.float32)
    f = cv2.GaussianBlur(f, (0, 0), 1.0 + 10.0 * a)
    dark = np.array([16.0, 11.0, 10.0], np.float32)
    out = f * (1.0 - a) + dark[None, None, :] * a
    return np.clip(out, 0, 255).astype(np.uint8)


@dataclass
class EffectsState:
    """What the effects did at one frame (for truth and tests)."""

    smoke_density: float = 0.0
    contamination_coverage: float = 0.0
    deformation: str = ""
    extraction: float = 0.0
    extra: dict = field(default_factory=dict)
