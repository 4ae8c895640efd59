"""The tissue: an analytic height field of organ-like lobes, its texture and its mesh.

Why analytic: the truth (tip occlusion, working distance, where a press touches) is
computed against the same closed-form surface the mesh is sampled from, so truth and
image agree to the mesh resolution without ray casts into pybullet.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from sim import textures


class TissueSurface:
    """Analytic relief of the tissue: overlapping organ-like lobes on a plane.

    Lobe profile: flat top with rounded shoulders and a wobbly outline; lobes merge
    with a smooth maximum, so creases form where organs meet.
    """

    N_HARM = 4

    def __init__(self, centre_xy: Sequence[float], z0: float, half: float, seed: int) -> None:
        self.cx, self.cy = float(centre_xy[0]), float(centre_xy[1])
        self.z0, self.half = float(z0), float(half)
        rng = np.random.default_rng([int(seed), 7919])
        # One broad low lobe under the view centre (bowel/mesentery), others around it.
        specs = [(0.0, 0.0, 0.075, 0.055, 0.004, 1)]
        labels = [1, 2, 4, 3, 1, 4, 2, 1, 4, 3, 1, 2]
        for i, lab in enumerate(labels):
            ang = 2 * np.pi * i / len(labels) + rng.uniform(-0.4, 0.4)
            r = rng.uniform(0.04, 0.16)
            a = rng.uniform(0.04, 0.09)
            specs.append((r * np.cos(ang), r * np.sin(ang), a, a * rng.uniform(0.45, 0.9),
                          rng.uniform(0.005, 0.014) if lab != 3 else rng.uniform(0.003, 0.006), lab))
        s = np.array([sp[:5] for sp in specs], float)
        self.lx, self.ly, self.la, self.lb, self.lh = (s[:, i] for i in range(5))
        self.lab = np.array([sp[5] for sp in specs], int)
        n = len(specs)
        self.lth = rng.uniform(0, np.pi, n)
        self.harm_amp = rng.uniform(0.0, 0.09, (n, self.N_HARM)) / np.arange(1, self.N_HARM + 1) ** 0.5
        self.harm_ph = rng.uniform(0, 2 * np.pi, (n, self.N_HARM))
        self.smooth_k = 0.002  # m, width of the rounded creases

    def contributions(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(n_lobes, ...) height of each lobe above the base plane at (x, y)."""
        x = np.asarray(x, np.float64)[None] - self.cx
        y = np.asarray(y, np.float64)[None] - self.cy
        sh = (-1,) + (1,) * (x.ndim - 1)
        dx, dy = x - self.lx.reshape(sh), y - self.ly.reshape(sh)
        c, s = np.cos(self.lth).reshape(sh), np.sin(self.lth).reshape(sh)
        U = (c * dx + s * dy) / self.la.reshape(sh)
        V = (-s * dx + c * dy) / self.lb.reshape(sh)
        rr = np.sqrt(U * U + V * V) + 1e-12
        z = (U + 1j * V) / rr          # e^{i phi}: harmonics without arctan2/cos
        zm = z * z
        wob = np.ones_like(rr)
        for m in range(self.N_HARM):
            coef = (self.harm_amp[:, m] * np.exp(1j * self.harm_ph[:, m])).reshape(sh)
            wob += (coef * zm).real
            zm = zm * z
        r = rr / wob
        tt = np.clip((1.0 - r) / 0.45, 0.0, 1.0)  # 0 at the outline, 1 on the plateau
        prof = tt * tt * (3.0 - 2.0 * tt)
        return self.lh.reshape(sh) * prof

    def _smax(self, c: np.ndarray) -> np.ndarray:
        out = c[0]
        k = self.smooth_k
        for i in range(1, c.shape[0]):
            b = c[i]
            h = np.maximum(k - np.abs(out - b), 0.0) / k
            out = np.maximum(out, b) + h * h * k * 0.25
        return out

    def relief(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = self.contributions(x, y)
        return self._smax(np.concatenate([c, np.zeros((1,) + c.shape[1:])], axis=0))

    def height(self, x: float | np.ndarray, y: float | np.ndarray) -> float | np.ndarray:
        """World z of the tissue surface at (x, y) (the base plane outside the patch)."""
        z = self.z0 + self.relief(np.asarray(x, float), np.asarray(y, float))
        return float(z) if np.ndim(z) == 0 else z

    def bounds(self) -> tuple[float, float, float, float]:
        return self.cx - self.half, self.cx + self.half, self.cy - self.half, self.cy + self.half

    # ------------------------------------------------------------------ assets
    def texture_rgb(self, size: int, seed: int) -> np.ndarray:
        """Texture in OBJ layout: row r <-> y = y1 - (r + .5) L/size, col c <-> x = x0 + (c + .5) L/size."""
        import cv2

        x0, x1, y0, y1 = self.bounds()
        L = x1 - x0
        # The lobe fields are smooth: evaluate them on a coarse grid and upsample.
        n_c = min(size, 512)
        g = (np.arange(n_c) + 0.5) / n_c * L
        X, Y = np.meshgrid(x0 + g, y1 - g)
        c_coarse = self.contributions(X, Y).astype(np.float32)
        n_lab = max(textures.TISSUE_COLOURS) + 1
        labs = np.concatenate([[0], self.lab])
        w = np.zeros((n_lab, size, size), np.float32)
        crease = np.zeros((size, size), np.float32)
        c_full = np.stack([cv2.resize(ci, (size, size), interpolation=cv2.INTER_CUBIC) for ci in c_coarse])
        np.maximum(c_full, 0.0, out=c_full)
        for r0 in range(0, size, 256):  # row chunks keep the memory small
            c = c_full[:, r0:r0 + 256]
            # Soft class weights; the background (label 0) competes with a small constant.
            scores = np.concatenate([np.full((1,) + c.shape[1:], 0.0008, np.float32), c], axis=0)
            e = np.exp((scores - scores.max(axis=0, keepdims=True)) / 0.0006)
            e /= e.sum(axis=0, keepdims=True)
            for i, lab in enumerate(labs):
                w[lab, r0:r0 + 256] += e[i]
            srt = np.sort(np.concatenate([c, np.zeros((1,) + c.shape[1:], np.float32)], axis=0), axis=0)
            c1, c2 = srt[-1], srt[-2]
            near = np.clip(1.0 - np.abs(c1 - c2) / 0.0015, 0.0, 1.0)
            foot = np.clip((c1 - 0.0003) / 0.0012, 0.0, 1.0)
            crease[r0:r0 + 256] = (near * foot) ** 1.5
        return textures.tissue_texture(w, crease, seed, L)

    def obj_text(self, n: int) -> str:
        """Wavefront OBJ of the height field: n x n cells, uv over the patch, analytic-ish normals."""
        x0, x1, y0, y1 = self.bounds()
        xs, ys = np.linspace(x0, x1, n + 1), np.linspace(y0, y1, n + 1)
        X, Y = np.meshgrid(xs, ys)  # row i <-> y index
        Z = self.height(X, Y)
        e = 1e-4
        zx = (self.height(X + e, Y) - self.height(X - e, Y)) / (2 * e)
        zy = (self.height(X, Y + e) - self.height(X, Y - e)) / (2 * e)
        N = np.stack([-zx, -zy, np.ones_like(zx)], axis=-1)
        N /= np.linalg.norm(N, axis=-1, keepdims=True)
        U = (X - x0) / (x1 - x0)
        V = (Y - y0) / (y1 - y0)
        lines = ["# lapcam tissue height field"]
        lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in zip(X.ravel(), Y.ravel(), Z.ravel())]
        lines += [f"vt {a:.6f} {b:.6f}" for a, b in zip(U.ravel(), V.ravel())]
        lines += [f"vn {a:.5f} {b:.5f} {c:.5f}" for a, b, c in N.reshape(-1, 3)]
        idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1) + 1
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        for i, j, k, m in zip(a, b, c, d):
            lines.append(f"f {i}/{i}/{i} {j}/{j}/{j} {k}/{k}/{k}")
            lines.append(f"f {i}/{i}/{i} {k}/{k}/{k} {m}/{m}/{m}")
        return "\n".join(lines) + "\n"


def add_tissue_grain(rgb: np.ndarray, seed: int, extent_m: float, amount: float) -> np.ndarray:
    """Multiply a tissue texture by 1 + amount * (fine fractal noise at ~1-2 mm scale).

    The mucosal grain real tissue shows at close range. Without it the procedural texture
    has large smooth patches that are textureless at working distance, and a
    texture-persistence lens-contamination detector (view_quality) flags them as soon as
    the camera holds still (measured: S_cont 0.2-0.34 on clean frames; 0.02 with 8 %).
    """
    size = rgb.shape[0]
    rng = np.random.default_rng([int(seed), 6151])
    n = textures.fbm((size, size), rng, base_cells=max(4, int(extent_m / 0.0016)), octaves=2)
    return np.clip(rgb.astype(np.float32) * (1.0 + float(amount) * n)[..., None], 0, 255).astype(np.uint8)
