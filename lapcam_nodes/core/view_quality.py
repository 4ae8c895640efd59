"""View-quality signals: focus F(t), contrast C(t), lens contamination S_cont(t).

This is the ONE implementation of these signals: the online lens-cleaning
supervisor node and the offline event parser both call it, so what is mined offline
is what runs online (paper, "View-Quality Constraint Events").

Signals (all computed at a fixed working resolution: the image is resized so that
its short side is ``work_short_side`` px, 256 by default, which makes the numbers
comparable between the 256x256 real footage and the 640x480 rendered frames):

- Field of view R_surg: laparoscopes show a circular field stop; its black corners
  are static, textureless and would look like contamination.  A map pixel is inside
  the field when the brightest channel of its local mean exceeds ``fov_dark_level``
  (a dark-red blood blob keeps a bright red channel, so it stays inside), eroded
  by ``fov_erode_px`` so that the field-stop edge itself does not count as texture.
- Focus F = RMS gradient magnitude (Tenengrad, Sobel on the lightly blurred grey
  image) divided by the mean grey level, over R_surg.  The paper uses the median
  gradient magnitude; on the 25 real smoke pairs that ranks only 18/25 smoky
  images below their clear twins (JPEG noise dominates the median of a mostly flat
  image), the brightness-normalised Tenengrad ranks 25/25.  Dividing by the mean
  makes F, like C, invariant to a global gain (automatic gain control).
- Contrast C = std / mean of the grey level over R_surg (intensity coefficient of
  variation, the paper's definition).  In all 25 real smoke pairs the smoky image
  has the lower C.
- Visibility V = sqrt((F / F_ref) * (C / C_ref)): geometric mean of the two
  ratios to a reference (the running clear-view baseline in the monitor).  A
  uniform haze of strength a and grey level h multiplies both ratios by the same
  factor (1 - a) mu / ((1 - a) mu + a h), so a threshold on V is the paper's
  "F < tau_F and C < tau_C" rule (with equal relative thresholds) there, and it is
  less noisy than either ratio alone.
- Lens contamination S_cont: the share of the field of view R_surg persistently
  degraded, i.e. an estimate of how much of the view the surgeon has lost (0..1).
  Per frame, on a coarse grid (one map cell per ``map_cell_px`` working pixels, 64x64
  at 256): B_t = "degraded" cells: local RMS gradient below ``tex_ratio`` x the frame's
  75th percentile inside R_surg (a lens blob is out of focus, so smooth) and not dark
  (``smooth_min_level``, and ``smooth_min_rel`` x the field's median grey level: a
  smooth dark cell is an instrument shaft or a shadow, also when smoke veils it), or
  abnormal colour (saturated blood red, pale-to-saturated fat yellow) with local
  gradient below ``colour_tex_ratio`` (red) or ``yellow_tex_ratio`` (yellow: fat lets
  part of the scene through) x that percentile; and W_t = "weakly degraded"
  cells, the same with the looser ``weak_*`` ratios (the soft, partly see-through rim
  of a splatter, or fat that lets 5-20 % of the scene through).  Relative to the
  frame, so a global haze (which lowers all gradients together) is a visibility
  problem, not contamination.  Two channels give contaminated cores:

  * motion channel: the most recent moving frames adding up to K_w =
    ``motion_window_s`` (1.2 s: smooth tissue drifting slowly through the view stays
    smooth over 0.8 s) of motion, within ``motion_horizon_s``; a core cell
    is degraded in >= ``tau_persist`` (0.9) of them.  The scene moves over a cell and
    makes it textured in some frames, a blob fixed on the lens keeps it degraded in
    all of them.  A frame counts as moving when >= ``motion_min_fraction`` of the
    live cells changed (``motion_gate``); still frames are skipped (not a restart),
    and with no motion the channel holds its last cells.  Lens test (``lens_check``):
    the inside of a large smooth organ drifting a few cells back and forth stays smooth
    too (the clean simulated procedures' false withdrawals), so a region the channel finds
    counts only when it is fixed in the image.  The scene's motion is tracked frame to
    frame (a similarity fitted by RANSAC to corners tracked by Lucas-Kanade on a
    half-resolution grey image, picked off instruments, the field stop and weakly degraded
    cells: a splatter's own edge would pull a whole-image estimate to zero); once it has moved
    ``lens_min_travel_cells`` within the window, the weakly degraded share of each window
    cell is computed twice, at fixed image positions and following the scene, over a band
    of ``lens_band_cells`` round the region's edge (image border, field stop and
    instruments left out).  A splatter's edge is sharp (0 or 1) in the first and blurred
    in the second, where the scene swept under it; a tissue edge the other way round:
    kept when blur(image) < ``lens_edge_ratio`` x blur(scene) and blur(scene) >=
    ``lens_min_scene_blur`` (``lens_edge_stay`` while already kept).  With less travel
    only regions kept before stay (while they persist); a region with no edge in sight
    is not counted by this channel.
  * change channel (the view still in >= ``change_still_min`` of the last K_w): a
    core cell is weakly degraded in >= tau_persist of the last K_w and its history
    (frames older than K_w, from still frames only, decaying over
    ``change_bg_tau_s``, at least ``change_bg_min_s`` of it) was clear: weakly
    degraded in at most ``change_bg_max`` of it.  A splatter lands on tissue that was
    visible; a smooth patch of tissue in a still view has been smooth all along, so
    a still clean view never reads as contamination, and a splatter needs no motion
    to be seen.  Sustained motion forgets the history (another part of the scene);
    contaminated cells keep theirs frozen.  Weakly degraded cells whose colour moved
    ``change_colour_levels`` away from their history extend a core (a splatter over
    tissue that was already smooth).  Landing memory (``change_keep_landing``): a cell
    that turns weakly degraded while the view is still and its history is clear is a
    candidate from that moment; it is a core once it has stayed weakly degraded in
    >= tau_persist of the K_w since, whatever the view did meanwhile, and is dropped
    otherwise.  Without it a view that starts moving right after the landing (in the
    closed loop the tracker takes the splatter for the tool and the controller chases
    it for 0.6-1.4 s) forgets the clear history before the window is full, and the
    splatter then reads as "smooth all along".

  The cores (regions under ``min_region_frac`` of the field dropped) grow
  ``grow_cells`` into persistently weakly degraded cells, gaps of ``close_cells`` are
  closed (a sharp edge behind a see-through splatter shows through as a line) and
  enclosed holes up to ``fill_hole_frac`` filled.  S_cont = contaminated cells /
  R_surg cells.  Graded response: S_cont >= ``tau_report`` is reported (the sample's
  ``reported``, its reason), S_cont >= ``tau_cont`` is CONTAMINATED (which, held,
  starts a cleaning).  Figures: ``python scripts/eval_cleaning.py --small``
  (benchmarks/cleaning.txt) and docs/view_quality/README.md.  Limitations: a blob
  present before the history exists, in a view that never moves, is not seen; large
  smooth regions that stay smooth while the view moves (the out-of-focus abdominal
  wall at the field-stop edge of the real clip) read as a few per cent.

Levels (``ViewQualityMonitor``), matching lapcam_msgs/msg/ViewQuality.msg:
CLEAR=0, MILD=1, SEVERE=2, CONTAMINATED=3.

Reference choice: thresholds on F and C are relative to a running baseline of
clear-view values, the ``baseline_percentile`` (90th) of F and of C over the last
``baseline_window_s`` (30 s).  A high percentile tracks the best recent view, so
the same thresholds work on real footage and rendered frames whose absolute F and
C differ by factors of several; smoke must last most of the window before it drags
the baseline down (then the level decays to CLEAR: a scene that stays hazy for
half a minute becomes the new reference; documented limitation).  Until
``baseline_min_s`` of history exists the level is CLEAR ("warming up").  Fixed
references can be given instead (``reference_focus``, ``reference_contrast``).

Hysteresis: MILD / SEVERE are entered when V stays below the enter threshold for
``t_min_s`` (T_min = 0.6 s) and left when V stays above the (higher) exit threshold
for T_min, so a single bad frame never flips the level.  CONTAMINATED is entered as
soon as S_cont >= tau_cont (the persistence window already demands 0.72-1.1 s of
evidence: 90 % of K_w; ``contamination_min_s`` adds more; the supervisor then holds
it for ``contamination_hold_s``) and left when S_cont has
stayed below ``tau_cont_exit`` for T_min.  CONTAMINATED wins over MILD/SEVERE.

Input images: H x W (grey) or H x W x 3 (RGB, the ROS rgb8 order; set
``channel_order="bgr"`` for OpenCV-read images), uint8 (0..255) or float (0..1),
short side >= 32 px.  Anything else raises ValueError saying what is wrong.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from lapcam_nodes.core import npstats
from lapcam_nodes.core.images import check_pixels

__all__ = [
    "CLEAR",
    "MILD",
    "SEVERE",
    "CONTAMINATED",
    "LEVEL_NAMES",
    "ViewQualityParams",
    "FrameAnalysis",
    "ViewQualitySample",
    "ViewQualityMonitor",
    "analyse",
    "focus",
    "contrast",
    "visibility",
    "visibility_score",
    "degraded_cells",
]

#: levels as on the wire (lapcam_msgs/ViewQuality LEVEL_*; tests/test_msg_constants.py keeps them equal)
CLEAR, MILD, SEVERE, CONTAMINATED = 0, 1, 2, 3
LEVEL_NAMES = {CLEAR: "clear", MILD: "mild", SEVERE: "severe", CONTAMINATED: "contaminated"}


@dataclass
class ViewQualityParams:
    """All thresholds of the view-quality signals. Pixel sizes are working pixels."""

    # --- working resolution and field of view
    work_short_side: int = 256        # px; images are resized to this short side first
    blur_sigma_px: float = 1.0        # Gaussian pre-blur before gradients (sensor/JPEG noise)
    channel_order: str = "rgb"        # "rgb" (ROS rgb8, sim) or "bgr" (cv2.imread)
    fov_dark_level: float = 20.0      # grey levels; brightest channel of local mean below = outside the field stop
    fov_erode_px: int = 8             # erode the field so the field-stop edge is not texture
    min_fov_fraction: float = 0.05    # below this fraction of the image visible: "no visible field"
    # --- contamination map
    map_cell_px: int = 4              # one map cell per 4x4 working pixels (64x64 at 256)
    local_window_px: int = 8          # box window of the local gradient energy / local mean
    tex_ref_percentile: float = 75.0  # frame reference of local texture (robust to a large blob)
    tex_ratio: float = 0.20           # degraded: local RMS gradient < 0.20 x reference
    colour_tex_ratio: float = 0.25    # abnormal-colour cells: degraded below 0.25 x reference (0.40 took
                                      # smooth shadowed red tissue of the simulator for blood)
    smooth_min_level: float = 45.0    # grey level: a dark smooth cell is an instrument shaft or a shadow,
                                      # not a lens smudge (blood is caught by its colour); a still black
                                      # shaft otherwise reads as contamination (seen on the simulator)
    smooth_min_rel: float = 0.6       # ... and so is one darker than 0.6 x the field's median grey level: smoke
                                      # veils a black shaft to grey 55-75 (median 130), and the controller keeps
                                      # the tool where it is in the image while the scene moves behind it
    colour_min_saturation: int = 150  # 0..255 (OpenCV HSV)
    red_hue_max: int = 8              # OpenCV hue 0..180: red is <= 8 or >= 180 - 8
    red_min_value: int = 80            # darker "red" is a shadowed or reflecting dark shaft (V 35-65)
    red_max_value: int = 180          # blood on the lens is dark (V ~ 120); brightly lit smooth red
                                      # tissue (V > 200 on the simulator) is not blood
    yellow_hue_range: tuple[int, int] = (15, 35)
    yellow_min_value: int = 100
    yellow_min_saturation: int = 90   # fat on the lens is pale (S ~ 120 on the simulator); the real clip
                                      # reads the same with 80-150
    yellow_tex_ratio: float = 0.45    # yellow cells: degraded below 0.45 x reference.  Fat lets 5-20 % of the
                                      # scene through: its cells read 0.16 / 0.23 / 0.42 x reference (25/50/75th
                                      # percentile), so 0.25 saw half of it; textured yellow tissue of the
                                      # simulator is below 0.45 in 8 % of its cells, which do not persist
                                      # through motion (the real clip has few yellow cells: 15 % below 0.45)
    weak_tex_ratio: float = 0.45      # "weakly degraded" (the soft, partly see-through rim of a blob):
    weak_colour_tex_ratio: float = 0.60  # texture below these ratios; only counts next to a contaminated core
    motion_gate: bool = True          # motion channel: count a frame only when the view moved
    motion_horizon_s: float = 3.0     # the motion channel's K_w of moving frames must lie within this
    motion_cell_change: float = 2.0   # grey levels of local-mean change that make a cell "changed"
    motion_min_fraction: float = 0.01 # the view moved when this fraction of the non-degraded cells changed
                                      # since the last frame (real video: >= 0.065 in 95 % of frames; the
                                      # simulator with a still camera and a moving tool: <= 0.011)
    lens_check: bool = True           # motion channel: a region counts only when its edges stay put in the image
                                      # while the scene moves behind it (smooth tissue moves with the scene)
    shift_max_points: int = 80        # scene motion: corners tracked per frame (RANSAC similarity) ...
    shift_min_points: int = 8         # ... fewer tracked: the frame's shift is unknown (adds nothing)
    lens_min_travel_cells: float = 1.0  # the scene must have moved this far (cells) within the window to tell
                                      # (less: only regions kept before stay); 2.0 delayed a blob on the real
                                      # clip to 1.29 s (the motion window is 1.2 s)
    lens_band_cells: int = 3          # the test looks at a band this many cells each side of a region's edge
    lens_edge_ratio: float = 0.8      # on the lens: its edge blur in image coordinates < 0.8 x its blur in scene
                                      # coordinates (a tissue region: the reverse) ...
    lens_edge_stay: float = 0.95      # ... (a region already counted stays while below 0.95 x: hysteresis) ...
    lens_min_scene_blur: float = 0.08 # ... and its edge swept across the scene: scene-coordinate blur >= 0.08
                                      # (a large smooth organ that passed the ratio read 0.03-0.06 with 4-10 cells
                                      # of travel on the clean procedures; 20-50 % splatters 0.10-0.38 when first
                                      # kept, scripts/eval_cleaning.py)
    persist_window_s: float = 0.8     # K_w (paper)
    motion_window_s: float | None = 1.2  # the motion channel's K_w of motion (None: persist_window_s).  Smooth
                                      # tissue (the simulator's blood-red and yellow organs) drifting slowly
                                      # through the view stays smooth over 0.8 s of motion (0.13-0.18 on 3 clean
                                      # procedures), not over 1.2 s (<= 0.11); a splatter is then seen at +1.1 s
    tau_persist: float = 0.9          # persistence threshold (paper)
    change_channel: bool = True       # still views: a cell that turned degraded and stayed so is contaminated
    change_bg_tau_s: float = 5.0      # time constant of a cell's degraded-history (frames older than K_w)
    change_bg_min_s: float = 1.5      # history needed before a cell's change is trusted (else unknown)
    change_bg_max: float = 0.2        # "was clear before": degraded in at most this share of its history
    change_on_weak: bool = True       # the change channel works on the weakly degraded map (history and now)
    change_colour_levels: float = 25.0  # still view: weak cells next to a core whose colour moved this far
                                      # (RGB distance, grey levels) from their history are covered too
    change_still_min: float = 0.8     # the change channel needs this share of still frames in K_w; below
                                      # it the view is moving and the cells' history is forgotten
    change_keep_landing: bool = True  # a cell that turned weakly degraded while its still history was clear
                                      # stays a candidate through later motion (the view moves right after a
                                      # splatter lands: the controller chases a tool it no longer sees); it
                                      # counts once weakly degraded in >= tau_persist of the K_w since then
    grow_cells: int = 1               # grow the contaminated cores this many cells into weakly degraded ones
    close_cells: int = 2              # morphological closing (cells) of the contaminated regions
    fill_hole_frac: float = 0.02      # holes (non-contaminated cells enclosed by contamination) up to this
                                      # share of the field of view are counted as covered
    min_region_frac: float = 0.01     # contaminated regions smaller than this share of the field are dropped
    tau_report: float = 0.05          # S_cont >= this: coverage reported (below the withdrawal threshold)
    tau_cont: float = 0.12            # S_cont threshold: CONTAMINATED, starts a cleaning (paper: 0.12)
    tau_cont_exit: float = 0.09       # leave CONTAMINATED below this (hysteresis)
    contamination_min_s: float = 0.0  # extra hold before CONTAMINATED (window already ~0.72 s)
    # --- levels from visibility V relative to the baseline
    mild_enter: float = 0.70          # V below -> MILD (after T_min)
    mild_exit: float = 0.78           # V above -> leave MILD (after T_min)
    severe_enter: float = 0.40        # V below -> SEVERE (after T_min)
    severe_exit: float = 0.48         # V above -> leave SEVERE (after T_min)
    t_min_s: float = 0.6              # T_min (paper): minimum duration of a level change
    # --- running clear-view baseline
    baseline_window_s: float = 30.0
    baseline_percentile: float = 90.0
    baseline_min_s: float = 1.0       # history needed before levels are reported
    baseline_sample_dt_s: float = 0.1 # baseline history is decimated to one sample per 0.1 s
    reference_focus: float | None = None     # fixed F_ref instead of the running baseline
    reference_contrast: float | None = None  # fixed C_ref instead of the running baseline
    # --- stream handling
    max_gap_s: float = 1.0            # a larger gap between frames restarts the windows

    def __post_init__(self) -> None:
        if self.channel_order not in ("rgb", "bgr"):
            raise ValueError(f"channel_order must be 'rgb' or 'bgr', not {self.channel_order!r}")
        if not (self.severe_enter < self.severe_exit <= self.mild_enter < self.mild_exit):
            raise ValueError("need severe_enter < severe_exit <= mild_enter < mild_exit")
        if not (0.0 < self.tau_cont_exit <= self.tau_cont <= 1.0):
            raise ValueError("need 0 < tau_cont_exit <= tau_cont <= 1")
        if not (0.0 < self.tau_report <= self.tau_cont):
            raise ValueError("need 0 < tau_report <= tau_cont")
        if self.work_short_side < 32 or self.map_cell_px < 1 or self.persist_window_s <= 0:
            raise ValueError("work_short_side >= 32, map_cell_px >= 1, persist_window_s > 0")


@dataclass
class FrameAnalysis:
    """Everything one frame gives (shared by the stateless functions and the monitor)."""

    focus: float              # F
    contrast: float           # C
    mean_grey: float          # mean grey level over R_surg (0..255)
    fov_fraction: float       # fraction of map cells inside R_surg
    roi: np.ndarray           # bool map (cells inside R_surg)
    degraded: np.ndarray      # bool map, B_t (False outside R_surg)
    local_mean: np.ndarray    # float32 map, local mean grey level
    weak: np.ndarray | None = None  # bool map, weakly degraded (looser ratios; includes B_t)
    cell_rgb: np.ndarray | None = None  # float32 (mh, mw, 3) mean colour per cell, RGB order (grey: 3x grey)
    shift_grey: np.ndarray | None = None  # uint8 (2 mh, 2 mw) grey for the scene shift
    shift_mask: np.ndarray | None = None  # uint8, same size: 255 where scene features may be tracked (not dark)
    texture: np.ndarray | None = None     # float32 map, local RMS gradient E (the offline parser's texture mask)


@dataclass
class ViewQualitySample:
    t: float
    focus: float              # F(t)
    contrast: float           # C(t)
    contamination: float      # S_cont(t)
    level: int                # CLEAR / MILD / SEVERE / CONTAMINATED
    reason: str
    visibility: float = float("nan")   # V(t) relative to the reference (nan while warming up)
    focus_ref: float = float("nan")
    contrast_ref: float = float("nan")
    contaminated: bool = False         # S_cont >= tau_cont on this frame (before level hysteresis)
    reported: bool = False             # S_cont >= tau_report: the coverage is reported to the surgeon


_DEFAULT = ViewQualityParams()
#: float32 w * v for v = 0..255 and the grey weights w of R, G, B
_GREY_LUT = [np.float32(w) * np.arange(256, dtype=np.float32) for w in (0.299, 0.587, 0.114)]
#: px; shorter frames carry too few cells for the contamination map
MIN_SIDE = 32


def _to_working(img: np.ndarray, p: ViewQualityParams) -> np.ndarray:
    h, w = img.shape[:2]
    s = p.work_short_side / min(h, w)
    size = (max(1, int(round(w * s))), max(1, int(round(h * s))))
    if size == (w, h):
        return img
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    return cv2.resize(img, size, interpolation=interp)


def analyse(img: np.ndarray, params: ViewQualityParams | None = None) -> FrameAnalysis:
    """Compute F, C and the degraded map B_t of one frame (stateless)."""
    p = params or _DEFAULT
    # resize first (uint8 resizing is about twice as fast), then work in float32
    im8 = _to_working(np.ascontiguousarray(check_pixels(img, MIN_SIDE, grey_ok=True)), p)
    im = im8.astype(np.float32)
    colour = im.ndim == 3
    if colour and im8.dtype == np.uint8 and im8.shape[2] == 3:
        # same values as the float path below, from contiguous planes (about twice as fast)
        c8 = cv2.split(im8)
        r8, g8, b8 = (c8[0], c8[1], c8[2]) if p.channel_order == "rgb" else (c8[2], c8[1], c8[0])
        # 0.299 r + 0.587 g + 0.114 b: each product looked up (the float32 products NumPy forms)
        grey = cv2.LUT(r8, _GREY_LUT[0]) + cv2.LUT(g8, _GREY_LUT[1]) + cv2.LUT(b8, _GREY_LUT[2])
        brightest = cv2.max(cv2.max(r8, g8), b8).astype(np.float32)
    elif colour:
        r, g_, b = (im[..., 0], im[..., 1], im[..., 2]) if p.channel_order == "rgb" else (
            im[..., 2], im[..., 1], im[..., 0])
        grey = 0.299 * r + 0.587 * g_ + 0.114 * b
        brightest = np.maximum(np.maximum(r, g_), b)
    else:
        grey = im
        brightest = im
    grey = np.ascontiguousarray(grey, dtype=np.float32)
    cs = p.map_cell_px
    H, W = grey.shape
    mh, mw = H // cs, W // cs
    Hc, Wc = mh * cs, mw * cs
    grey = grey[:Hc, :Wc]
    brightest = np.ascontiguousarray(brightest[:Hc, :Wc], dtype=np.float32)

    gb = cv2.GaussianBlur(grey, (0, 0), p.blur_sigma_px) if p.blur_sigma_px > 0 else grey
    gx = cv2.Sobel(gb, cv2.CV_32F, 1, 0, ksize=3) * 0.125
    gy = cv2.Sobel(gb, cv2.CV_32F, 0, 1, ksize=3) * 0.125
    e = gx * gx + gy * gy

    k = (p.local_window_px, p.local_window_px)
    e_loc = cv2.resize(cv2.boxFilter(e, -1, k), (mw, mh), interpolation=cv2.INTER_AREA)
    E = np.sqrt(np.maximum(e_loc, 0.0))
    M = cv2.resize(cv2.boxFilter(grey, -1, k), (mw, mh), interpolation=cv2.INTER_AREA)
    Bmax = cv2.resize(cv2.boxFilter(brightest, -1, k), (mw, mh), interpolation=cv2.INTER_AREA)

    fov = (Bmax > p.fov_dark_level).astype(np.uint8)
    er = int(math.ceil(p.fov_erode_px / cs))
    if er > 0 and not fov.all():
        # pad with ones so the image border itself does not erode the field
        fov = cv2.erode(fov, np.ones((2 * er + 1, 2 * er + 1), np.uint8),
                        borderType=cv2.BORDER_CONSTANT, borderValue=1)
    roi = fov.astype(bool)
    fov_fraction = float(roi.mean())
    degraded = np.zeros_like(roi)
    weak = np.zeros_like(roi)
    if colour:
        small_f = cv2.resize(im[:Hc, :Wc], (mw, mh), interpolation=cv2.INTER_AREA)
        cell_rgb = small_f if p.channel_order == "rgb" else small_f[..., ::-1]
    else:
        cell_rgb = np.repeat(cv2.resize(grey, (mw, mh), interpolation=cv2.INTER_AREA)[..., None], 3, axis=2)
    cell_rgb = np.ascontiguousarray(cell_rgb, dtype=np.float32)
    if fov_fraction < p.min_fov_fraction:
        return FrameAnalysis(0.0, 0.0, float(grey.mean()), fov_fraction, roi, degraded, M, weak, cell_rgb,
                             texture=E)
    # grey at two pixels per cell for the scene's shift between frames; dark pixels (instruments, which
    # the controller keeps still in the image while the scene moves, and the field stop) carry no scene
    # features
    ss = (2 * mw, 2 * mh)
    shift_grey = np.clip(cv2.resize(grey, ss, interpolation=cv2.INTER_AREA), 0, 255).astype(np.uint8)
    s_bright = cv2.resize(brightest, ss, interpolation=cv2.INTER_AREA)
    lit = (s_bright >= p.smooth_min_rel * float(npstats.median(s_bright.ravel()))).astype(np.uint8) * 255
    shift_mask = cv2.erode(lit, np.ones((5, 5), np.uint8))

    pix = np.repeat(np.repeat(roi, cs, axis=0), cs, axis=1)
    gv = grey[pix]
    mu = float(gv.mean())
    sd = float(gv.std())
    ten = math.sqrt(float(e[pix].mean()))
    F = ten / mu if mu > 1e-6 else 0.0
    C = sd / mu if mu > 1e-6 else 0.0

    ref = float(npstats.percentile(E[roi], p.tex_ref_percentile))
    if ref > 1e-6:
        bright = M >= max(p.smooth_min_level, p.smooth_min_rel * float(npstats.median(M[roi])))
        degraded = (E < p.tex_ratio * ref) & bright
        weak = (E < p.weak_tex_ratio * ref) & bright
        if colour:
            small = np.clip(small_f, 0, 255).astype(np.uint8)
            hsv = cv2.cvtColor(small, cv2.COLOR_RGB2HSV if p.channel_order == "rgb" else cv2.COLOR_BGR2HSV)
            hh, ss, vv = hsv[..., 0], hsv[..., 1], hsv[..., 2]
            red = ((hh <= p.red_hue_max) | (hh >= 180 - p.red_hue_max)) & (vv >= p.red_min_value) & (vv <= p.red_max_value)
            red &= ss >= p.colour_min_saturation
            ylo, yhi = p.yellow_hue_range
            yellow = (hh >= ylo) & (hh <= yhi) & (vv >= p.yellow_min_value) & (ss >= p.yellow_min_saturation)
            odd = red | yellow
            degraded |= (red & (E < p.colour_tex_ratio * ref)) | (yellow & (E < p.yellow_tex_ratio * ref))
            weak |= odd & (E < p.weak_colour_tex_ratio * ref)
        degraded &= roi
        weak = (weak & roi) | degraded
    return FrameAnalysis(F, C, mu, fov_fraction, roi, degraded, M, weak, cell_rgb, shift_grey, shift_mask, E)


def focus(img: np.ndarray, params: ViewQualityParams | None = None) -> float:
    """F: brightness-normalised RMS gradient magnitude over the field of view."""
    return analyse(img, params).focus


def contrast(img: np.ndarray, params: ViewQualityParams | None = None) -> float:
    """C: std / mean of the grey level over the field of view."""
    return analyse(img, params).contrast


def visibility(f: float, c: float, focus_ref: float = 1.0, contrast_ref: float = 1.0) -> float:
    """V = sqrt((F / F_ref) (C / C_ref)); 0 when a value or reference is not positive."""
    if not (f > 0 and c > 0 and focus_ref > 0 and contrast_ref > 0):
        return 0.0
    return math.sqrt((f / focus_ref) * (c / contrast_ref))


def visibility_score(img: np.ndarray, params: ViewQualityParams | None = None,
                     focus_ref: float = 1.0, contrast_ref: float = 1.0) -> float:
    """Stateless visibility of one image (references default to 1: a ranking score)."""
    a = analyse(img, params)
    return visibility(a.focus, a.contrast, focus_ref, contrast_ref)


def degraded_cells(img: np.ndarray, params: ViewQualityParams | None = None) -> np.ndarray:
    """B_t: bool map (one cell per map_cell_px working pixels) of locally degraded cells."""
    return analyse(img, params).degraded


class ViewQualityMonitor:
    """Stateful F / C / S_cont with a running baseline, persistence window and levels.

    ``update(img, t)`` takes frames in time order (t in seconds).  A frame whose t is
    earlier than the previous one (a bag looping) or more than ``max_gap_s`` after it
    restarts the windows (the baseline is kept when time only jumps forward).
    """

    def __init__(self, params: ViewQualityParams | None = None) -> None:
        self.p = params or ViewQualityParams()
        self.last_analysis: FrameAnalysis | None = None   # of the last frame (the offline parser reuses its maps)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        self._baseline: deque[tuple[float, float, float]] = deque()
        self._baseline_refs: tuple | None = None   # (percentile, F_ref, C_ref) of the deque as it is
        self._last_baseline_t = -math.inf
        self._reset_windows()
        self._fog_level = CLEAR
        self._cont = False
        self._last_t: float | None = None

    def lens_cleaned(self) -> None:
        """The lens was just wiped: forget the contamination evidence (not the clear-view
        baseline, nor the cells' degraded history), so an old persistence value cannot
        re-trigger a cleaning."""
        self._reset_persistence()
        self._reset_change_window()
        self._m_mask = None
        self._mask = None
        self._s_cont = 0.0
        self._cont = False
        self._cont_since = self._clean_since = None

    def _reset_persistence(self) -> None:
        # (t, degraded int32, moving seconds, scene transform (3x3, cells), weakly degraded float32 0/1)
        self._win: deque[tuple[float, np.ndarray, float, np.ndarray, np.ndarray]] = deque()
        self._counts: np.ndarray | None = None
        self._moving_time = 0.0
        self._lens_kept: np.ndarray | None = None   # motion-channel cells the lens test kept last time

    def _reset_change_window(self) -> None:
        self._awin: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray, bool, np.ndarray]] = deque()
        self._n_moved = 0
        self._acount_s: np.ndarray | None = None
        self._acount_w: np.ndarray | None = None
        self._awin_start: float | None = None
        self._weak_persist: np.ndarray | None = None
        self._recoloured: np.ndarray | None = None   # weak-persistent cells whose colour left their history
        self._land_t0: np.ndarray | None = None      # per cell: when it turned degraded on a clear history (nan: no)

    def _reset_history(self) -> None:
        self._bg_w: np.ndarray | None = None   # decayed seconds of history per cell
        self._bg_s: np.ndarray | None = None   # decayed degraded seconds per cell
        self._bg_c: np.ndarray | None = None   # decayed colour x seconds per cell (mean colour of the history)
        self._bg_last_t: float | None = None

    def _view_moved(self, a: FrameAnalysis) -> bool:
        prev, self._prev_mean = getattr(self, "_prev_mean", None), a.local_mean
        if prev is None or prev.shape != a.local_mean.shape or not a.roi.any():
            return True
        # Among the cells that can show motion: a large blob on the lens must not hide it.
        live = a.roi & ~a.degraded
        if not live.any():
            return True
        changed = np.abs(a.local_mean - prev)[live] >= self.p.motion_cell_change
        return float(changed.mean()) >= self.p.motion_min_fraction

    def _reset_windows(self) -> None:
        self._reset_persistence()
        self._reset_change_window()
        self._reset_history()
        self._m_mask: np.ndarray | None = None   # motion channel's last contaminated cells
        self._scene_T = np.eye(3)                 # scene motion since the windows started: window-start cell
                                                  # coordinates (x, y) -> this frame's (similarity transform)
        self._prev_shift: tuple[np.ndarray, ...] | None = None   # previous frame's (grey, lit, weak, roi)
        self._mask: np.ndarray | None = None     # last contaminated cells (both channels, grown)
        self._shape: tuple[int, ...] | None = None
        self._s_cont = 0.0
        self._below_since: dict[int, float | None] = {MILD: None, SEVERE: None}
        self._above_since: dict[int, float | None] = {MILD: None, SEVERE: None}
        self._cont_since: float | None = None
        self._clean_since: float | None = None

    @property
    def level(self) -> int:
        return CONTAMINATED if self._cont else self._fog_level

    @property
    def contamination_mask(self) -> np.ndarray | None:
        """The cells counted in the last S_cont (None before the first full window)."""
        return self._mask

    # ------------------------------------------------------------------ update
    def update(self, img: np.ndarray, t: float) -> ViewQualitySample:
        p = self.p
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"t must be a number, got {t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        a = analyse(img, p)  # raises ValueError on bad images before any state changes
        self.last_analysis = a
        note = ""
        if self._last_t is not None:
            if t < self._last_t:
                self.reset()
                note = "time went backwards: monitor reset; "
            elif t - self._last_t > p.max_gap_s:
                self._reset_windows()
                note = f"gap of {t - self._last_t:.2f} s: windows restarted; "
        if self._shape is not None and self._shape != a.roi.shape:
            self._reset_windows()       # the resolution changed: the maps no longer line up
        self._shape = a.roi.shape
        if p.lens_check:
            self._update_scene_shift(a)
        # interval to the previous frame of each window (0 right after a restart)
        dt = 0.0 if (self._last_t is None or not self._awin) else t - self._last_t
        self._last_t = t

        moved = self._view_moved(a) or not p.motion_gate
        if moved:
            m = self._update_persistence(a, t, dt)
            if m is not None:
                self._m_mask = m
        # else: persistence through motion only means "on the lens" while the scene moves
        # behind it; a still frame adds nothing and the motion channel holds its last cells.
        c = self._update_change(a, t, dt, moved)
        if self._m_mask is None and c is None:
            s_cont = self._s_cont
        else:
            seeds = np.zeros_like(a.roi)
            if self._m_mask is not None:
                seeds |= self._m_mask
            if c is not None:
                seeds |= c
            self._mask = self._regions(seeds, a)
            n_roi = int(a.roi.sum())
            s_cont = self._s_cont = float(self._mask.sum()) / n_roi if n_roi else 0.0
        f_ref, c_ref, ready = self._update_baseline(a, t)
        v = visibility(a.focus, a.contrast, f_ref, c_ref) if ready else float("nan")

        if a.fov_fraction < p.min_fov_fraction:
            v = 0.0 if ready else v
        self._update_fog(v, t, ready)
        flagged = s_cont >= p.tau_cont
        self._update_contamination(s_cont, t)

        lvl = self.level
        if lvl == CONTAMINATED:
            reason = (f"contaminated: S_cont {s_cont:.3f}, {100 * s_cont:.0f} % of the view "
                      f"(enter >= {p.tau_cont}, exit < {p.tau_cont_exit})")
        elif not ready:
            reason = "warming up: building the clear-view baseline"
        elif a.fov_fraction < p.min_fov_fraction:
            reason = f"no visible field ({a.fov_fraction:.2f} of the image lit)"
            if lvl != SEVERE:
                reason += f"; level {LEVEL_NAMES[lvl]} until T_min"
        else:
            reason = (f"{LEVEL_NAMES[lvl]}: visibility {v:.2f} of baseline "
                      f"(mild < {p.mild_enter}, severe < {p.severe_enter})")
        reported = s_cont >= p.tau_report
        if reported and lvl != CONTAMINATED:
            reason += (f"; lens contamination {100 * s_cont:.0f} % of the view reported "
                       f"(cleaning starts at {100 * p.tau_cont:.0f} %; ask for one by voice)")
        return ViewQualitySample(t=t, focus=a.focus, contrast=a.contrast, contamination=s_cont,
                                 level=lvl, reason=note + reason, visibility=v,
                                 focus_ref=f_ref, contrast_ref=c_ref, contaminated=bool(flagged),
                                 reported=bool(reported))

    def _update_persistence(self, a: FrameAnalysis, t: float, dt: float) -> np.ndarray | None:
        """Motion channel: cells degraded in >= tau_persist of the most recent moving frames
        that add up to K_w of motion (still frames in between are skipped, not a reset;
        frames older than ``motion_horizon_s`` are dropped)."""
        p = self.p
        if self._counts is None:
            self._counts = np.zeros(a.degraded.shape, np.int32)
            self._moving_time = 0.0
        kw = p.motion_window_s if p.motion_window_s is not None else p.persist_window_s
        d = a.degraded.astype(np.int32)
        step = min(dt, p.max_gap_s) if dt > 0 else 0.0
        weak = (a.weak if a.weak is not None else a.degraded).astype(np.float32)
        self._win.append((t, d, step, self._scene_T.copy(), weak))
        self._counts += d
        self._moving_time += step
        while self._win and (t - self._win[0][0] > p.motion_horizon_s - 1e-9
                             or self._moving_time - self._win[0][2] >= kw - 1e-6):
            _, d0, s0, _, _ = self._win.popleft()
            self._counts -= d0
            self._moving_time -= s0
        n = len(self._win)
        if n == 0 or self._moving_time < kw - 1e-6:
            return None
        m = (self._counts >= p.tau_persist * n - 1e-9) & a.roi
        return self._on_lens(m, a) if p.lens_check else m

    def _update_scene_shift(self, a: FrameAnalysis) -> None:
        """Accumulate the scene's motion since the windows started: a similarity transform
        (shift, zoom, roll: the scope pivots and slides in the trocar) fitted with RANSAC to
        corners tracked from the previous frame (pyramidal Lucas-Kanade).  Corners are
        picked only on lit, not weakly degraded cells, so neither a splatter's rim (fixed in
        the image) nor an instrument (held still by the controller) pulls the estimate; with
        fewer than ``shift_min_points`` consistent ones the frame adds nothing."""
        p = self.p
        g = a.shift_grey
        prev = self._prev_shift
        self._prev_shift = None if g is None else (g, a.shift_mask, a.weak if a.weak is not None else a.degraded, a.roi)
        if g is None or prev is None or prev[0].shape != g.shape:
            return
        g0, lit0, weak0, roi0 = prev
        cells = (roi0 & ~cv2.dilate(weak0.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool))
        mask = cv2.bitwise_and(lit0, np.repeat(np.repeat(cells, 2, axis=0), 2, axis=1).astype(np.uint8) * 255)
        pts = cv2.goodFeaturesToTrack(g0, maxCorners=p.shift_max_points, qualityLevel=0.01, minDistance=4,
                                      mask=mask, blockSize=5)
        if pts is None or len(pts) < p.shift_min_points:
            return
        nxt, ok, _ = cv2.calcOpticalFlowPyrLK(g0, g, pts, None, winSize=(11, 11), maxLevel=2)
        ok = ok.ravel().astype(bool)
        if int(ok.sum()) < p.shift_min_points:
            return
        M, inl = cv2.estimateAffinePartial2D(pts[ok], nxt[ok], method=cv2.RANSAC, ransacReprojThreshold=1.0)
        if M is None or inl is None or int(inl.sum()) < p.shift_min_points:
            return
        step = np.eye(3)
        step[:2] = M
        step[:2, 2] *= 0.5   # half-resolution pixels -> cells (two pixels per cell)
        self._scene_T = step @ self._scene_T
        T = self._scene_T
        if np.abs(T[:2, 2]).max() > 1e4 or not 1e-2 < abs(np.linalg.det(T[:2, :2])) < 1e2:
            # only transforms relative to this frame are used: re-base a long run's product
            inv = np.linalg.inv(T)
            self._win = deque((t0, d0, s0, T0 @ inv, w0) for t0, d0, s0, T0, w0 in self._win)
            self._scene_T = np.eye(3)

    def _on_lens(self, m: np.ndarray, a: FrameAnalysis) -> np.ndarray:
        """Keep the motion channel's regions that are fixed in the image, drop those that move
        with the scene.  Persistence alone cannot tell a splatter from a large smooth organ
        drifting a few cells: the inside of both stays smooth.  Their edges differ: over the
        window, the weakly degraded share of a band round a splatter's edge is sharp (0 or 1)
        where the image is held still and blurred where the scene is (the edge swept across
        it); a tissue edge the other way round.  Until the scene has moved
        ``lens_min_travel_cells`` within the window only cells kept before that still persist
        are kept (too little motion to tell anything new)."""
        p = self.p
        if not m.any():
            self._lens_kept = m
            return m
        prev = self._lens_kept if self._lens_kept is not None and self._lens_kept.shape == m.shape else None
        H, W = m.shape
        # where each cell of this frame was, scene-wise, in every window frame
        now_inv = np.linalg.inv(self._scene_T)
        back = [w[3] @ now_inv for w in self._win]
        corners = np.array([[0, 0, 1], [W, 0, 1], [0, H, 1], [W, H, 1]], float).T
        travel = max(float(np.abs((B @ corners)[:2] - corners[:2]).max()) for B in back)
        if travel < p.lens_min_travel_cells:
            # too little motion to tell: what was kept stays while it persists, nothing new is added
            self._lens_kept = m & prev if prev is not None else np.zeros_like(m)
            return self._lens_kept
        n = len(self._win)
        p_img = np.zeros((H, W), np.float32)
        p_scn = np.zeros((H, W), np.float32)
        cover = np.zeros((H, W), np.float32)
        ones = np.ones((H, W), np.float32)
        warp = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        for (_, _, _, _, weak), B in zip(self._win, back):
            p_img += weak
            p_scn += cv2.warpAffine(weak, B[:2], (W, H), flags=warp, borderValue=0.0)
            cover += cv2.warpAffine(ones, B[:2], (W, H), flags=warp, borderValue=0.0)
        p_img /= n
        p_scn /= np.maximum(cover, 1.0)
        blur_img = 4.0 * p_img * (1.0 - p_img)
        blur_scn = 4.0 * p_scn * (1.0 - p_scn)
        # where an edge says nothing: the image border and field stop (a region cut by them is
        # sharp there in image coordinates), instruments (held still in the image by the
        # controller) and cells the scene shift moved out of view
        b = p.lens_band_cells
        kb = np.ones((2 * b + 1, 2 * b + 1), np.uint8)
        usable = np.zeros((H, W), bool)
        usable[b:H - b, b:W - b] = True
        usable &= cv2.erode(a.roi.astype(np.uint8), kb, borderType=cv2.BORDER_CONSTANT, borderValue=1) > 0
        usable &= cover >= 0.8 * n
        if a.cell_rgb is not None and a.roi.any():
            c = a.cell_rgb
            bright = npstats.channel_max(c)
            dark = (bright < p.smooth_min_rel * float(npstats.median(bright[a.roi]))).astype(np.uint8)
            usable &= cv2.dilate(dark, np.ones((5, 5), np.uint8)) == 0
        out = np.zeros_like(m)
        ncomp, lab, stats, _ = cv2.connectedComponentsWithStats(m.astype(np.uint8), connectivity=8)
        min_area = p.min_region_frac * max(int(a.roi.sum()), 1)   # smaller regions are dropped later anyway
        for c in range(1, ncomp):
            x, y, w, h, area = stats[c]
            if area < min_area:
                continue
            # the region's box grown by the band (morphology on the box only)
            y0, y1, x0, x1 = max(0, y - b), min(H, y + h + b), max(0, x - b), min(W, x + w + b)
            comp = lab[y0:y1, x0:x1] == c
            c8 = comp.astype(np.uint8)
            band = ((cv2.dilate(c8, kb) > 0) & (cv2.erode(c8, kb) == 0)
                    & usable[y0:y1, x0:x1])
            if not band.any():
                continue   # no edge in sight: it cannot show that it is on the lens
            bi = float(blur_img[y0:y1, x0:x1][band].mean())
            bs = float(blur_scn[y0:y1, x0:x1][band].mean())
            if prev is not None and prev[y0:y1, x0:x1][comp].mean() >= 0.5:
                keep = bi < p.lens_edge_stay * bs
            else:
                keep = bi < p.lens_edge_ratio * bs and bs >= p.lens_min_scene_blur
            if keep:
                out[y0:y1, x0:x1] |= comp
        self._lens_kept = out
        return out

    def _update_change(self, a: FrameAnalysis, t: float, dt: float, moved: bool) -> np.ndarray | None:
        """Change channel (every frame, moving or still): cells degraded in >= tau_persist
        of the last K_w whose history before the window was clear (degraded in at most
        ``change_bg_max`` of it).  A splatter lands on tissue that was visible; a smooth
        patch of tissue in a still view has been smooth all along.  Also keeps the
        weakly-degraded persistence (all frames) used to grow the cores."""
        p = self.p
        self._recoloured = None
        if self._acount_s is None:
            self._acount_s = np.zeros(a.degraded.shape, np.int32)
            self._acount_w = np.zeros(a.degraded.shape, np.int32)
            self._awin_start = t
        ds = a.degraded.astype(np.int32)
        dw = a.weak.astype(np.int32) if a.weak is not None else ds
        self._awin.append((t, ds, dw, a.roi, moved, a.cell_rgb))
        self._acount_s += ds
        self._acount_w += dw
        self._n_moved += int(moved)
        while self._awin and self._awin[0][0] <= t - p.persist_window_s + 1e-9:
            t0, s0, w0, r0, m0, c0 = self._awin.popleft()
            self._acount_s -= s0
            self._acount_w -= w0
            self._n_moved -= int(m0)
            if not m0:   # only still frames describe what the cell normally looks like
                self._add_history(t0, w0 if p.change_on_weak else s0, r0, c0)
        n = len(self._awin)
        still = 1.0 - self._n_moved / max(n, 1)
        if n and still < p.change_still_min and self._bg_w is not None:
            # the view is moving: what the cells showed before is another part of the scene
            keep = self._mask if self._mask is not None and self._mask.shape == self._bg_w.shape else None
            if keep is None:
                self._bg_w[:] = 0.0
                self._bg_s[:] = 0.0
                self._bg_c[:] = 0.0
            else:
                self._bg_w[~keep] = 0.0
                self._bg_s[~keep] = 0.0
                np.copyto(self._bg_c, 0.0, where=~keep[..., None])   # = [~keep] = 0, faster on 3 channels
        landed = self._update_landing(a, t, n, still)
        covered = (t - self._awin_start) + (dt if dt > 0 else 0.0)
        if n == 0 or covered < p.persist_window_s - 1e-6:
            self._weak_persist = None
            return None
        need = p.tau_persist * n - 1e-9
        self._weak_persist = (self._acount_w >= need) & a.roi
        if not p.change_channel or self._bg_w is None:
            return None if not p.change_channel else np.zeros_like(a.roi)
        known = self._bg_w >= p.change_bg_min_s - 1e-9
        was_clear = known & (self._bg_s <= p.change_bg_max * np.maximum(self._bg_w, 1e-9))
        core = self._weak_persist if p.change_on_weak else (self._acount_s >= need)
        if landed is not None:
            # landed on a clear history and weakly degraded over the K_w since, whatever the view did
            mature = (t - self._land_t0) >= p.persist_window_s - 1e-6
            ok = mature & self._weak_persist
            self._land_t0[mature & ~self._weak_persist] = np.nan   # it showed texture again: not on the lens
            landed = ok
        if still < p.change_still_min:
            return landed if landed is not None else np.zeros_like(a.roi)
        # cells whose colour moved away from their still history: a splatter over tissue that was
        # already smooth (a clear-history core next to it extends over them, see _regions)
        ref = self._bg_c / np.maximum(self._bg_w, 1e-9)[..., None]
        if a.cell_rgb is not None:
            # np.linalg.norm(axis=2) written out: the same sum in the same order, ~5x faster
            d2 = np.square(a.cell_rgb - ref)
            shift = np.sqrt(d2[..., 0] + d2[..., 1] + d2[..., 2])
        else:
            shift = np.zeros(a.roi.shape)
        self._recoloured = known & self._weak_persist & (shift >= p.change_colour_levels)
        out = core & was_clear & a.roi
        return out | landed if landed is not None else out

    def _update_landing(self, a: FrameAnalysis, t: float, n: int, still: float) -> np.ndarray | None:
        """Landing candidates (``change_keep_landing``): while the view is still, a cell that is
        weakly degraded now and whose still history is known and clear becomes a candidate
        (its time kept in ``_land_t0``); the caller confirms it once it has stayed weakly
        degraded over K_w, or drops it.  Returns the candidate map (None: off / no history)."""
        p = self.p
        if not (p.change_channel and p.change_keep_landing):
            return None
        if self._land_t0 is None or self._land_t0.shape != a.roi.shape:
            self._land_t0 = np.full(a.roi.shape, np.nan, np.float64)
        self._land_t0[~a.roi] = np.nan
        if self._bg_w is not None and n and still >= p.change_still_min:
            known = self._bg_w >= p.change_bg_min_s - 1e-9
            was_clear = known & (self._bg_s <= p.change_bg_max * np.maximum(self._bg_w, 1e-9))
            weak = a.weak if a.weak is not None else a.degraded
            new = weak & was_clear & a.roi & np.isnan(self._land_t0)
            self._land_t0[new] = t
        return ~np.isnan(self._land_t0)

    def _add_history(self, t0: float, d: np.ndarray, roi: np.ndarray, rgb: np.ndarray | None = None) -> None:
        """Fold a frame that left the window into each cell's decayed degraded history.
        Cells counted as contaminated are frozen (a blob must not become 'always there'),
        cells outside the field (scope out, field stop) learn nothing."""
        p = self.p
        if self._bg_w is None:
            self._bg_w = np.zeros(d.shape, np.float32)
            self._bg_s = np.zeros(d.shape, np.float32)
            self._bg_c = np.zeros(d.shape + (3,), np.float32)
        step = 0.0 if self._bg_last_t is None else min(max(t0 - self._bg_last_t, 0.0), p.max_gap_s)
        self._bg_last_t = t0
        if step <= 0.0:
            return
        upd = roi if self._mask is None or self._mask.shape != roi.shape else roi & ~self._mask
        k = math.exp(-step / p.change_bg_tau_s)
        # every cell computed, the updated ones written (the same floats as indexing with upd: faster)
        np.copyto(self._bg_w, self._bg_w * k + step, where=upd)
        np.copyto(self._bg_s, self._bg_s * k + step * d, where=upd)
        if rgb is not None and rgb.shape[:2] == d.shape:
            np.copyto(self._bg_c, self._bg_c * k + step * rgb, where=upd[..., None])

    def _regions(self, seeds: np.ndarray, a: FrameAnalysis) -> np.ndarray:
        """Contaminated cells from the persistent cores: regions smaller than
        ``min_region_frac`` dropped, grown ``grow_cells`` into persistently weakly
        degraded cells (the soft, partly see-through rim), enclosed holes up to
        ``fill_hole_frac`` of the field filled."""
        p = self.p
        roi = a.roi
        n_roi = int(roi.sum())
        mask = seeds & roi
        if not mask.any() or n_roi == 0:
            return mask
        m8 = mask.astype(np.uint8)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(m8, connectivity=8)
        small = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] < p.min_region_frac * n_roi) + 1
        if small.size:
            m8[np.isin(lab, small)] = 0
        if not m8.any():
            return m8.astype(bool)
        k3 = np.ones((3, 3), np.uint8)
        if self._recoloured is not None and self._recoloured.shape == m8.shape and self._recoloured.any():
            ext = (self._recoloured & roi).astype(np.uint8)
            for _ in range(256):   # geodesic reconstruction of the cores within the recoloured cells
                grown = m8 | (cv2.dilate(m8, k3) & ext)
                if np.array_equal(grown, m8):
                    break
                m8 = grown
        weak = self._weak_persist if self._weak_persist is not None else a.weak
        if weak is not None and p.grow_cells > 0:
            w8 = (weak & roi).astype(np.uint8)
            k3 = np.ones((3, 3), np.uint8)
            for _ in range(p.grow_cells):
                m8 = m8 | (cv2.dilate(m8, k3) & w8)
        if p.close_cells > 0:
            # bridge thin gaps (a sharp edge behind a see-through blob shows through as a line)
            kc = np.ones((2 * p.close_cells + 1, 2 * p.close_cells + 1), np.uint8)
            m8 = cv2.morphologyEx(m8, cv2.MORPH_CLOSE, kc, borderType=cv2.BORDER_CONSTANT, borderValue=0) & roi
        if p.fill_hole_frac > 0:
            free = (roi & (m8 == 0)).astype(np.uint8)
            n, lab, stats, _ = cv2.connectedComponentsWithStats(free, connectivity=4)
            # a hole is enclosed: it touches neither the image border nor the field stop
            edge = (roi == 0).astype(np.uint8)
            edge = cv2.dilate(edge, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
            touching = np.unique(lab[(edge > 0) & (free > 0)])
            holes = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] <= p.fill_hole_frac * n_roi
                     and k not in set(touching.tolist())]
            if holes:
                m8[np.isin(lab, holes)] = 1
        return m8.astype(bool) & roi

    def _update_baseline(self, a: FrameAnalysis, t: float) -> tuple[float, float, bool]:
        p = self.p
        if a.fov_fraction >= p.min_fov_fraction and t - self._last_baseline_t >= p.baseline_sample_dt_s - 1e-9:
            self._baseline.append((t, a.focus, a.contrast))
            self._baseline_refs = None
            self._last_baseline_t = t
        while self._baseline and self._baseline[0][0] < t - p.baseline_window_s:
            self._baseline.popleft()
            self._baseline_refs = None
        if self._baseline:
            # the percentiles change only when the (decimated) history does: most frames reuse them
            refs = self._baseline_refs
            if refs is None or refs[0] != p.baseline_percentile:
                fs = np.fromiter((b[1] for b in self._baseline), float)
                cs = np.fromiter((b[2] for b in self._baseline), float)
                refs = self._baseline_refs = (p.baseline_percentile, float(npstats.percentile(fs, p.baseline_percentile)),
                                              float(npstats.percentile(cs, p.baseline_percentile)))
            f_ref, c_ref = refs[1], refs[2]
            span = t - self._baseline[0][0]
        else:
            f_ref = c_ref = float("nan")
            span = -1.0
        if p.reference_focus is not None:
            f_ref = float(p.reference_focus)
        if p.reference_contrast is not None:
            c_ref = float(p.reference_contrast)
        fixed = p.reference_focus is not None and p.reference_contrast is not None
        ready = fixed or span >= p.baseline_min_s - 1e-9
        return f_ref, c_ref, ready

    def _update_fog(self, v: float, t: float, ready: bool) -> None:
        p = self.p
        if not ready or not math.isfinite(v):
            self._below_since = {MILD: None, SEVERE: None}
            self._above_since = {MILD: None, SEVERE: None}
            return
        enter = {MILD: p.mild_enter, SEVERE: p.severe_enter}
        exit_ = {MILD: p.mild_exit, SEVERE: p.severe_exit}
        for X in (MILD, SEVERE):
            if v < enter[X]:
                self._below_since[X] = self._below_since[X] if self._below_since[X] is not None else t
            else:
                self._below_since[X] = None
            if v > exit_[X]:
                self._above_since[X] = self._above_since[X] if self._above_since[X] is not None else t
            else:
                self._above_since[X] = None
        held = lambda since: since is not None and t - since >= p.t_min_s - 1e-9  # noqa: E731
        for X in (SEVERE, MILD):
            if X > self._fog_level and held(self._below_since[X]):
                self._fog_level = X
                return
        while self._fog_level > CLEAR and held(self._above_since[self._fog_level]):
            self._fog_level -= 1

    def _update_contamination(self, s: float, t: float) -> None:
        p = self.p
        if not self._cont:
            if s >= p.tau_cont:
                self._cont_since = self._cont_since if self._cont_since is not None else t
                if t - self._cont_since >= p.contamination_min_s - 1e-9:
                    self._cont = True
                    self._clean_since = None
            else:
                self._cont_since = None
        else:
            if s < p.tau_cont_exit:
                self._clean_since = self._clean_since if self._clean_since is not None else t
                if t - self._clean_since >= p.t_min_s - 1e-9:
                    self._cont = False
                    self._cont_since = None
            else:
                self._clean_since = None
