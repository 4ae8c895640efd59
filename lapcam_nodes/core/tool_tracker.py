"""Classical instrument-tip tracker (no learning, no rclpy).

Why this cue: laparoscopic tissue is red/pink/yellow (red channel well above blue),
while instruments are grey, black or silver, so they have almost no red-minus-blue
chroma, and under surgical smoke (a whitish, slightly bluish haze) they even turn
bluish while tissue stays reddish.  The per-pixel "redness" used here is

    rn = (R - B) / (max(R, G, B) + redness_offset)

which is brightness-normalised (dark tissue in shadow stays red) and damped for very
dark pixels (their chroma is noise).  A pixel is an instrument candidate when its
redness is well below the frame's typical tissue redness (an adaptive threshold, so
smoky, desaturated frames still work), it is not a specular highlight and not part
of the black field stop (the dark corners of real scopes: dark regions that hug the
image edge; a black shaft that reaches into the image is kept).

Instruments enter the view through the trocar, so a valid instrument component
touches the border of the field of view (the image border or the field stop) over a
short stretch (a strip along the edge is not an instrument), is elongated (PCA of
its pixels) and nearly convex, its tip is not on the border, and it is clearly less
red than the tissue ring around it.  In haze an instrument often merges with pale
tissue beside it; a component that fails (or passes weakly) is searched again at
stricter thresholds and after larger openings.  The tip is the centre of the distal
end of the component along its principal axis, away from where it enters.
Confidence grows with the contrast against the surrounding tissue, elongation, area
and convexity; in dense smoke the contrast collapses and the detector says "not
visible" rather than guessing.  Measured figures: docs/tracker/README.md.

Two entry points:
- ``detect_tip(image_rgb, params) -> TipDetection``: stateless, one frame;
- ``ToolTipTracker(params).update(image_rgb, t) -> TipDetection``: picks the
  candidate nearest the previous tip, smooths it in time, holds it for a short
  time through dropouts and needs a couple of detections before it reports a new
  instrument (fewer one-frame false positives).

Images are H x W x 3 RGB, uint8 (0..255) or float (0..1).  Anything else raises
ValueError with a message that says what was wrong (the node logs it and drops the
frame).  Processing runs at a reduced working resolution (long side
``work_long_side`` px), coordinates are returned in the input image's pixels with
the project's convention (pixel (u, v) = column, row; no half-pixel offset).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from lapcam_nodes.core import npstats
from lapcam_nodes.core.images import as_rgb8

__all__ = [
    "TrackerParams",
    "TipDetection",
    "detect_tip",
    "detect_candidates",
    "ToolTipTracker",
]


@dataclass
class TrackerParams:
    """All thresholds of the tracker. Pixel sizes are at the working resolution."""

    work_long_side: int = 320          # px; images are downscaled to this long side first
    # --- pixel classification ---
    redness_offset: float = 20.0       # grey levels added to max(R,G,B) in rn's denominator
    field_dark_v: int = 12             # max(R,G,B) <= this may be the black field stop ...
    stop_depth_fraction: float = 0.12  # ... if it hugs the picture's edge (within this x short side)
    bar_dark_share: float = 0.97       # edge rows/columns this dark are bars around the picture
    specular_min: int = 235            # min(R,G,B) >= this is a specular highlight (not classified)
    rel_threshold: float = 0.35        # instrument: rn < rel_threshold * median tissue rn ...
    thr_min: float = 0.0               # ... clipped to [thr_min, thr_max]
    thr_max: float = 0.12
    # --- morphology / components ---
    open_px: int = 3                   # opening kernel (removes speckle)
    close_px: int = 5                  # closing kernel (bridges highlights on metal)
    border_margin_px: int = 5          # "touches the border": within this of image edge / field stop
    rim_px: int = 12                   # rim of the field where thin structures are removed ...
    rim_open_px: int = 9               # ... by an opening with this kernel (0: off)
    min_tip_border_px: float = 8.0     # a tip closer than this to the border is not a tip
    min_border_pixels: int = 4         # component pixels inside the border band needed
    max_border_fraction: float = 0.35  # at most this fraction of the component in the band
    min_area_fraction: float = 0.003   # of the field area
    full_area_fraction: float = 0.03   # area at which the area term of confidence saturates
    min_elongation: float = 1.5        # sqrt(lambda1 / lambda2) of the pixel covariance
    full_elongation: float = 5.0
    min_solidity: float = 0.45         # area / convex-hull area (a shaft is nearly convex)
    full_solidity: float = 0.85
    # --- contrast / confidence ---
    ring_px: int = 7                   # width of the tissue ring around a component
    min_contrast: float = 0.08         # median ring rn - mean component rn
    full_contrast: float = 0.22
    min_confidence: float = 0.3        # visible only at or above this
    tip_band_px: float = 2.0           # tip = mean of boundary points within this of the far end,
    tip_band_width_fraction: float = 0.33  # or within this fraction of the shaft width if larger
    tip_regrow_px: int = 2             # regrow thin tips lost in the opening by this much
    level_offsets: tuple[float, ...] = (0.0, -0.06, -0.12)  # rn thresholds: thr + offset, loose first
    split_px: tuple[int, ...] = (7, 11)  # openings tried on a large component that fails
    split_min_area_factor: float = 3.0  # ... when it is at least this many times min area
    refine_below: float = 0.45         # passing components below this confidence are refined too
    duplicate_px: float = 12.0         # candidates with tips or entries this close are one
    max_candidates: int = 4
    # --- temporal (ToolTipTracker only) ---
    smoothing_tau_s: float = 0.04      # exponential smoothing time constant of the tip position
    reset_jump_px: float = 40.0        # jumps larger than this (input px) restart the smoothing
    gate_px: float = 60.0              # candidates farther than this from the track are new tools
    acquire_count: int = 2             # consecutive detections before a new track is reported
    hold_s: float = 0.15               # keep reporting the last tip through dropouts this long
    hold_confidence_decay: float = 0.5  # confidence multiplier reached at the end of a hold


@dataclass
class TipDetection:
    """Result of one frame. (u, v) are input-image pixels; NaN when not visible.

    The optional fields describe the winning component (for debugging/annotation);
    consumers that only steer the camera need ``visible, u, v, confidence``.
    """

    visible: bool
    u: float = float("nan")
    v: float = float("nan")
    confidence: float = 0.0
    entry_uv: tuple[float, float] | None = None      # where the instrument crosses the border
    axis: tuple[float, float] | None = None          # unit vector entry -> tip
    area_px: float = 0.0                             # input-image pixels
    elongation: float = 0.0
    contrast: float = 0.0
    solidity: float = 0.0
    contour: np.ndarray | None = field(default=None, repr=False)  # Nx2 (u, v) input pixels

    @staticmethod
    def none() -> "TipDetection":
        return TipDetection(visible=False)


# ----------------------------------------------------------------------------------
# input validation


# ----------------------------------------------------------------------------------
# single-frame detection


_KERNELS: dict[int, np.ndarray] = {}


def _kernel(n: int, rect: bool = False) -> np.ndarray:
    """Elliptic (shape-sensitive morphology) or square (fast, separable) kernel."""
    n = max(1, int(n))
    key = -n if rect else n
    k = _KERNELS.get(key)
    if k is None:
        shape = cv2.MORPH_RECT if rect else cv2.MORPH_ELLIPSE
        k = _KERNELS[key] = cv2.getStructuringElement(shape, (n, n))
    return k


def _cc(mask: np.ndarray):
    """connectedComponentsWithStats, with 16-bit labels when they cannot overflow
    (several times faster at the working resolution)."""
    h, w = mask.shape
    ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
    return cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)


def _features(rgb: np.ndarray, p: TrackerParams):
    """Redness map, usable-pixel mask, field mask and border band at working size."""
    r, g, b = cv2.split(rgb)       # contiguous planes: OpenCV's per-pixel ops run several times faster
    mx = cv2.max(cv2.max(r, g), b)
    mn = cv2.min(cv2.min(r, g), b)
    diff = cv2.subtract(r, b, dtype=cv2.CV_32F)
    den = cv2.add(mx, float(np.float32(p.redness_offset)), dtype=cv2.CV_32F)   # float(mx) + offset, in float32
    rn = cv2.divide(diff, den)
    stop = _field_stop(mx, p)
    field_mask = stop == 0
    usable = ((mn < p.specular_min) & field_mask).astype(np.uint8)
    # near the image edge or the black field stop: the border band (entry test),
    # the zone where a tip is "on the border", the rim (thin structures removed)
    band = _near_border(stop, p.border_margin_px)
    tip_zone = _near_border(stop, p.min_tip_border_px)
    rim = _near_border(stop, p.rim_px) if p.rim_px > 0 else None
    return rn, usable, field_mask, band, rim, tip_zone


def _picture_box(dark: np.ndarray, p: TrackerParams) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1) of the picture inside black bars (letterbox, pillarbox, a 5:4 picture
    in a 16:9 recording): edge rows / columns that are nearly all dark. Whole image if none."""
    h, w = dark.shape
    # dark.mean(axis=...) with the exact integer sums from OpenCV (same values, much faster)
    cols = cv2.reduce(dark, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() / h >= p.bar_dark_share
    rows = cv2.reduce(dark, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() / w >= p.bar_dark_share

    def run(flags: np.ndarray) -> int:
        n = int(np.argmin(flags)) if not flags.all() else flags.size
        return n if n >= 2 else 0       # one dark edge line is vignetting, not a bar

    x0, x1 = run(cols), w - run(cols[::-1])
    y0, y1 = run(rows), h - run(rows[::-1])
    if x1 - x0 < 0.25 * w or y1 - y0 < 0.25 * h:
        return 0, h, 0, w               # (nearly) all dark: no picture to frame
    return y0, y1, x0, x1


def _field_stop(mx: np.ndarray, p: TrackerParams) -> np.ndarray:
    """uint8 mask of everything outside the field of view: black bars around the picture,
    and the field stop inside it (the dark corners/crescents of real scopes).

    Why not simply "dark = outside": a black instrument shaft is as dark as the stop.
    Bars are whole dark rows/columns at the edges; the stop hugs the picture's edge (its
    pixels lie within ``stop_depth_fraction`` of the picture's short side from the nearest
    edge); a shaft reaches into the picture.
    """
    dark = (mx <= p.field_dark_v).astype(np.uint8)
    y0, y1, x0, x1 = _picture_box(dark, p)
    stop = np.ones_like(dark)
    stop[y0:y1, x0:x1] = _stop_in_picture(dark[y0:y1, x0:x1], p)
    return stop


def _stop_in_picture(dark: np.ndarray, p: TrackerParams) -> np.ndarray:
    if not (dark[0].any() or dark[-1].any() or dark[:, 0].any() or dark[:, -1].any()):
        return np.zeros_like(dark)          # nothing dark touches the edge: no stop
    h, w = dark.shape
    depth = p.stop_depth_fraction * min(h, w)
    n, labels, stats, _ = _cc(dark)
    stop = np.zeros_like(dark)
    # only components touching the image edge can be the stop (the others are shadows or tools)
    x, y, bw_, bh_ = stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3]
    edge = (x == 0) | (y == 0) | (x + bw_ >= w) | (y + bh_ >= h)
    for lab in np.flatnonzero(edge[1:]) + 1:
        x0, y0, bw, bh, area = (int(v) for v in stats[lab])
        sub = labels[y0:y0 + bh, x0:x0 + bw] == lab
        if not (x0 + bw <= depth or y0 + bh <= depth or x0 >= w - depth or y0 >= h - depth):
            # not inside one edge strip: look at how far its pixels reach inward
            ys, xs = np.nonzero(sub)
            xs = xs + x0
            ys = ys + y0
            d = np.minimum(np.minimum(xs, w - 1 - xs), np.minimum(ys, h - 1 - ys))
            if npstats.percentile(d, 95) > depth:
                continue
        stop[y0:y0 + bh, x0:x0 + bw][sub] = 1
    return stop


def _near_border(stop: np.ndarray, m: float) -> np.ndarray:
    """uint8 mask of pixels within m (Chebyshev distance) of the image edge or the stop."""
    m = max(1, int(round(m)))
    near = cv2.dilate(stop, _kernel(2 * m + 1, rect=True)) if stop.any() else np.zeros_like(stop)
    near[:m, :] = 1
    near[-m:, :] = 1
    near[:, :m] = 1
    near[:, -m:] = 1
    return near


def _clean(mask: np.ndarray, p: TrackerParams) -> np.ndarray:
    if p.open_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _kernel(p.open_px))
    if p.close_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _kernel(p.close_px))
    return mask


class _Frame:
    """Per-frame maps and limits shared by the component search (working pixels)."""

    def __init__(self, rn, usable, field_mask, band, tip_zone, n_field, p: TrackerParams, reject):
        self.rn, self.usable, self.field, self.band = rn, usable, field_mask, band
        self.tip_zone = tip_zone
        self.p = p
        self.reject = reject
        self.min_area = p.min_area_fraction * n_field
        self.full_area = max(self.min_area * 1.01, p.full_area_fraction * n_field)
        self.h, self.w = rn.shape


def _analyse(fr: _Frame, comp: np.ndarray, X0: int, Y0: int, area: int,
             exclude: np.ndarray | None = None, raw: np.ndarray | None = None):
    """Shape/contrast tests of one component (uint8 ROI mask at offset X0, Y0).

    Returns a candidate dict, or a rejection reason string.
    """
    p = fr.p
    H, W = comp.shape
    in_band = cv2.bitwise_and(comp, fr.band[Y0:Y0 + H, X0:X0 + W])
    mb = cv2.moments(in_band, binaryImage=True)
    n_band = mb["m00"]
    if n_band < p.min_border_pixels or n_band > p.max_border_fraction * area:
        return f"border pixels {int(n_band)}"
    m = cv2.moments(comp, binaryImage=True)
    c = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
    mu20, mu02, mu11 = m["mu20"] / m["m00"], m["mu02"] / m["m00"], m["mu11"] / m["m00"]
    tr, det = mu20 + mu02, mu20 * mu02 - mu11 * mu11
    disc = math.sqrt(max(0.0, tr * tr / 4.0 - det))
    l1, l2 = tr / 2.0 + disc, max(1e-9, tr / 2.0 - disc)
    elong = math.sqrt(l1 / l2)
    if elong < p.min_elongation:
        return f"elongation {elong:.2f}"
    theta = 0.5 * math.atan2(2.0 * mu11, mu20 - mu02)
    axis = np.array([math.cos(theta), math.sin(theta)])
    entry = np.array([mb["m10"] / n_band, mb["m01"] / n_band])
    if float((entry - c) @ axis) > 0:       # orient the axis entry -> tip
        axis = -axis
    # tip: centre of the distal end = mean of the boundary points within a band of
    # the far end (band ~ a third of the shaft width, at least tip_band_px). Why the
    # mean and not the single farthest point: open jaws, an obliquely seen blunt
    # shaft end and contour noise all make the farthest point jump between corners.
    # Thin distal parts removed by the opening are regrown into the raw mask first.
    tipmask = comp
    if raw is not None and p.tip_regrow_px > 0:
        for _ in range(p.tip_regrow_px):
            tipmask = cv2.dilate(tipmask, _kernel(3)) & raw
        tipmask |= comp
    contours, _ = cv2.findContours(tipmask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cont = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    s = (cont - c) @ axis
    width = math.sqrt(12.0 * l2)
    band = max(p.tip_band_px, p.tip_band_width_fraction * width)
    tip = cont[s >= float(s.max()) - band].mean(axis=0)
    tx = min(fr.w - 1, max(0, int(round(X0 + tip[0]))))
    ty = min(fr.h - 1, max(0, int(round(Y0 + tip[1]))))
    if fr.tip_zone[ty, tx]:
        return "tip on the border"        # a region hugging the edge, not an instrument

    hull_area = cv2.contourArea(cv2.convexHull(cont.astype(np.float32)))
    solidity = min(1.0, area / max(1.0, hull_area))
    if solidity < p.min_solidity:
        return f"solidity {solidity:.2f}"

    rp = p.ring_px
    ring = cv2.dilate(comp, _kernel(2 * rp + 1, rect=True))
    ring = (ring > 0) & (comp == 0) & fr.field[Y0:Y0 + H, X0:X0 + W]
    if exclude is not None:
        ring &= exclude == 0
    rn_roi = fr.rn[Y0:Y0 + H, X0:X0 + W]
    ring_vals = rn_roi[ring]
    if ring_vals.size < 10:
        return "no tissue around"
    contrast = float(npstats.median(ring_vals)) - cv2.mean(rn_roi, mask=comp)[0]
    if contrast < p.min_contrast:
        return f"contrast {contrast:.3f}"
    c_t = min(1.0, (contrast - p.min_contrast) / max(1e-6, p.full_contrast - p.min_contrast))
    e_t = min(1.0, (elong - p.min_elongation) / max(1e-6, p.full_elongation - p.min_elongation))
    a_t = min(1.0, (area - fr.min_area) / max(1e-6, fr.full_area - fr.min_area))
    s_t = min(1.0, max(0.0, (solidity - p.min_solidity)
                       / max(1e-6, p.full_solidity - p.min_solidity)))
    conf = (0.3 + 0.7 * c_t) * (0.5 + 0.5 * e_t) * (0.6 + 0.4 * a_t) * (0.6 + 0.4 * s_t)
    return dict(conf=conf, tip=tip + [X0, Y0], entry=entry + [X0, Y0], axis=axis,
                area=area, elong=elong, contrast=contrast, solidity=solidity,
                contour=cont + [X0, Y0])


def _best_conf(out: list[dict], start: int) -> float:
    return max((d["conf"] for d in out[start:]), default=0.0)


def _search(fr: _Frame, mask: np.ndarray, X0: int, Y0: int, level: int, thr: list[float],
            out: list[dict]) -> None:
    """Connected components of ``mask`` (ROI at X0, Y0) that look like instruments.

    A large component that fails, or passes with a confidence below
    ``refine_below``, is searched again: first at the next stricter redness
    threshold, then (unless it failed on contrast) after openings with larger
    kernels (``split_px``). Why: at a loose threshold an instrument often merges
    with a pale strip along the field edge or a whitish organ beside it.
    """
    p = fr.p
    n_lab, labels, stats, _ = _cc(mask)
    rp = p.ring_px
    for lab in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1:
        area = int(stats[lab, cv2.CC_STAT_AREA])
        if area < fr.min_area:
            break
        x0, y0, bw, bh = (int(stats[lab, k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                        cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
        # component ROI in frame coordinates, with room for the tissue ring
        gx0, gy0 = max(0, X0 + x0 - rp), max(0, Y0 + y0 - rp)
        gx1, gy1 = min(fr.w, X0 + x0 + bw + rp), min(fr.h, Y0 + y0 + bh + rp)
        comp = np.zeros((gy1 - gy0, gx1 - gx0), np.uint8)
        sub = labels[y0:y0 + bh, x0:x0 + bw] == lab
        comp[Y0 + y0 - gy0:Y0 + y0 - gy0 + bh, X0 + x0 - gx0:X0 + x0 - gx0 + bw][sub] = 1
        raw = ((fr.rn[gy0:gy1, gx0:gx1] < thr[level]).astype(np.uint8)
               & fr.usable[gy0:gy1, gx0:gx1])
        res = _analyse(fr, comp, gx0, gy0, area, raw=raw)
        if isinstance(res, dict):
            out.append(res)
            if res["conf"] >= p.refine_below:
                continue
            res = "weak"      # a weak pass is refined too; duplicates are merged later
        else:
            fr.reject(level, area, res)
        if area < p.split_min_area_factor * fr.min_area:
            continue
        n_before = len(out)
        if level + 1 < len(thr):
            rn_roi = fr.rn[gy0:gy1, gx0:gx1]
            stricter = _clean(((rn_roi < thr[level + 1]) & (comp > 0)).astype(np.uint8), p)
            _search(fr, stricter, gx0, gy0, level + 1, thr, out)
        if _best_conf(out, n_before) >= p.refine_below or res.startswith("contrast"):
            continue
        for k in p.split_px:
            opened = cv2.morphologyEx(comp, cv2.MORPH_OPEN, _kernel(k))
            n2, lab2, st2, _ = _cc(opened)
            for j in range(1, n2):
                a2 = int(st2[j, cv2.CC_STAT_AREA])
                if a2 < fr.min_area:
                    continue
                r2 = _analyse(fr, (lab2 == j).astype(np.uint8), gx0, gy0, a2, exclude=comp,
                              raw=raw & comp)
                if isinstance(r2, dict):
                    out.append(r2)
                else:
                    fr.reject(level, a2, f"split {k}: {r2}")
            if _best_conf(out, n_before) >= p.refine_below:
                break


def detect_candidates(image_rgb: np.ndarray, params: TrackerParams | None = None,
                      reasons: list | None = None) -> list[TipDetection]:
    """All instrument candidates of one frame, best first (may be empty).

    Each candidate's ``visible`` is True when its confidence reaches
    ``min_confidence``. Candidates with tips or entry points closer than
    ``duplicate_px`` are one instrument (the most confident is kept). Raises
    ValueError on an invalid image. ``reasons``, when a list is given, receives
    (level, area, why) for every rejected component (for tuning).
    """
    p = params or TrackerParams()
    rgb = as_rgb8(image_rgb)
    h0, w0 = rgb.shape[:2]
    scale = min(1.0, p.work_long_side / float(max(h0, w0)))
    if scale < 1.0:
        rgb = cv2.resize(rgb, (max(1, round(w0 * scale)), max(1, round(h0 * scale))),
                         interpolation=cv2.INTER_AREA)
    sx = w0 / rgb.shape[1]
    sy = h0 / rgb.shape[0]

    rn, usable, field_mask, band, rim, tip_zone = _features(rgb, p)
    n_field = int(np.count_nonzero(field_mask))
    if n_field < 0.05 * field_mask.size:
        return []
    tissue_med = float(npstats.median(rn[::2, ::2][field_mask[::2, ::2]]))
    thr0 = float(np.clip(p.rel_threshold * tissue_med, p.thr_min, p.thr_max))
    thr = [thr0 + off for off in p.level_offsets]

    def reject(level: int, area: int, why: str) -> None:
        if reasons is not None:
            reasons.append((level, area, why))

    fr = _Frame(rn, usable, field_mask, band, tip_zone, n_field, p, reject)
    mask0 = _clean(cv2.bitwise_and((rn < thr[0]).astype(np.uint8), usable), p)
    if rim is not None and p.rim_open_px > 1:
        # thin strips along the field edge (vignetting, haze at the rim) are not
        # instruments; an instrument crosses the rim as a thick band and survives
        opened = cv2.morphologyEx(mask0, cv2.MORPH_OPEN, _kernel(p.rim_open_px))
        mask0 = cv2.bitwise_or(cv2.bitwise_and(opened, rim), cv2.bitwise_and(mask0, 1 - rim))  # 0/1 masks
    found: list[dict] = []
    _search(fr, mask0, 0, 0, 0, thr, found)
    found.sort(key=lambda d: -d["conf"])
    kept: list[dict] = []
    for d in found:
        if all(np.linalg.norm(d["tip"] - e["tip"]) > p.duplicate_px
               and np.linalg.norm(d["entry"] - e["entry"]) > p.duplicate_px for e in kept):
            kept.append(d)
        if len(kept) >= p.max_candidates:
            break

    out: list[TipDetection] = []
    for d in kept:
        ax = np.array([d["axis"][0] * sx, d["axis"][1] * sy])
        ax /= np.linalg.norm(ax)
        out.append(TipDetection(
            visible=d["conf"] >= p.min_confidence,
            u=float(np.clip(d["tip"][0] * sx, 0.0, w0 - 1.0)),
            v=float(np.clip(d["tip"][1] * sy, 0.0, h0 - 1.0)),
            confidence=float(d["conf"]),
            entry_uv=(float(d["entry"][0] * sx), float(d["entry"][1] * sy)),
            axis=(float(ax[0]), float(ax[1])),
            area_px=float(d["area"] * sx * sy), elongation=float(d["elong"]),
            contrast=float(d["contrast"]), solidity=float(d["solidity"]),
            contour=d["contour"] * [sx, sy],
        ))
    return out


def detect_tip(image_rgb: np.ndarray, params: TrackerParams | None = None) -> TipDetection:
    """The best instrument tip of one frame, or ``TipDetection(visible=False)``.

    Stateless. Raises ValueError on an invalid image (lapcam_nodes.core.images.as_rgb8).
    """
    cands = detect_candidates(image_rgb, params)
    if cands and cands[0].visible:
        return cands[0]
    return TipDetection.none()


# ----------------------------------------------------------------------------------
# temporal tracker


class ToolTipTracker:
    """Stateful tip tracker: candidate association, smoothing, hysteresis.

    Why: the controller should neither chase one-frame false positives nor stop
    at every one-frame dropout (a highlight, a smoke puff). A new instrument must be
    seen ``acquire_count`` times in a row (within ``gate_px`` of each other); a
    tracked one is kept through dropouts for ``hold_s`` with decaying confidence;
    the position is exponentially smoothed with time constant ``smoothing_tau_s``
    (a jump larger than ``reset_jump_px`` restarts it). Time ``t`` is in seconds;
    if it goes backwards the tracker resets.
    """

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = params or TrackerParams()
        self.reset()

    def reset(self) -> None:
        self._uv: np.ndarray | None = None      # smoothed tip of the confirmed track
        self._conf = 0.0
        self._t_last: float | None = None       # time of the last update
        self._t_seen: float | None = None       # time the track was last measured
        self._pending: np.ndarray | None = None  # tentative new track
        self._pending_n = 0
        self._last_det: TipDetection | None = None
        self.last_candidates: list[TipDetection] = []

    @property
    def tracking(self) -> bool:
        return self._uv is not None

    def update(self, image_rgb: np.ndarray, t: float) -> TipDetection:
        """Process one frame taken at time ``t`` (s). Raises ValueError on bad input."""
        if not isinstance(t, (int, float, np.floating, np.integer)) or not math.isfinite(float(t)):
            raise ValueError(f"time stamp must be a finite number, got {t!r}")
        t = float(t)
        cands = detect_candidates(image_rgb, self.params)   # validates the image
        if self._t_last is not None and t < self._t_last:
            self.reset()
        self.last_candidates = cands        # every candidate of this frame, for callers that want more than one
        dt = 0.0 if self._t_last is None else t - self._t_last
        self._t_last = t
        return self._step([c for c in cands if c.visible], t, dt)

    def _step(self, cands: list[TipDetection], t: float, dt: float) -> TipDetection:
        p = self.params
        if self._uv is not None:
            # associate with the confirmed track
            best = None
            for c in cands:
                d = math.hypot(c.u - self._uv[0], c.v - self._uv[1])
                if d <= p.gate_px and (best is None or c.confidence > best.confidence):
                    best = c
            if best is not None:
                z = np.array([best.u, best.v])
                if np.linalg.norm(z - self._uv) > p.reset_jump_px or dt <= 0:
                    self._uv = z
                else:
                    a = 1.0 - math.exp(-dt / max(1e-6, p.smoothing_tau_s))
                    self._uv = self._uv + a * (z - self._uv)
                self._conf = best.confidence
                self._t_seen = t
                self._last_det = best
                return self._report(self._conf)
            # dropout: hold for a while
            age = t - (self._t_seen if self._t_seen is not None else t)
            if age <= p.hold_s:
                decay = 1.0 - (1.0 - p.hold_confidence_decay) * (age / max(1e-6, p.hold_s))
                return self._report(self._conf * decay)
            self._uv = None
            self._pending, self._pending_n = None, 0
        # no confirmed track: acquisition with hysteresis
        if not cands:
            self._pending, self._pending_n = None, 0
            return TipDetection.none()
        best = cands[0]
        z = np.array([best.u, best.v])
        if self._pending is not None and np.linalg.norm(z - self._pending) <= p.gate_px:
            self._pending_n += 1
        else:
            self._pending_n = 1
        self._pending = z
        if self._pending_n >= max(1, p.acquire_count):
            self._uv = z
            self._conf = best.confidence
            self._t_seen = t
            self._last_det = best
            self._pending, self._pending_n = None, 0
            return self._report(self._conf)
        return TipDetection.none()

    def _report(self, conf: float) -> TipDetection:
        d = self._last_det
        assert self._uv is not None
        return TipDetection(
            visible=True, u=float(self._uv[0]), v=float(self._uv[1]), confidence=float(conf),
            entry_uv=d.entry_uv if d else None, axis=d.axis if d else None,
            area_px=d.area_px if d else 0.0, elongation=d.elongation if d else 0.0,
            contrast=d.contrast if d else 0.0, solidity=d.solidity if d else 0.0,
            contour=d.contour if d else None,
        )
