"""Per-frame signals of the event parser, computed from images alone.

``SignalExtractor(params).update(t, rgb)`` takes the frames of one recording in time
order; ``finish()`` returns a ``Signals`` object (NumPy arrays, one value per frame).
Every frame is resized to the working resolution (short side
``SignalParams.work_short_side`` = 256 px) and then gives:

- tool tracking: ``ToolTipTracker`` (lapcam_nodes/core/tool_tracker.py) on the working
  image (``tracker_on_input``: on the recorded frame, one resize less) -> tip (u, v) in
  working px, visibility, confidence, and its component (M_tool);
- kinematic intent: tip speed |p_dot| and acceleration (working px/s, px/s^2) from a
  Savitzky-Golay fit of the tip trajectory (dropouts up to ``tip_max_gap_s`` are
  interpolated; 0 where no tool is seen).  The grasper aperture theta of the paper
  is not observable with this tracker and is left out;
- view quality: F, C, S_cont and the online visibility from
  ``ViewQualityMonitor`` (lapcam_nodes/core/view_quality.py: the same code the
  lens-cleaning supervisor runs; F/C/S_cont are not re-implemented here);
- camera motion (camera_motion.py, Appendix A): DIS dense flow between consecutive
  frames, RANSAC similarity fit on the background (grid points in the monitor's field
  of view, textured by its local RMS gradient, off the tools) -> (du, dv) per frame
  and the scale change d log s; with camera poses from the joint states, the parallax
  inverse depth at the centre (kinematic_depth.plane_parallax, on an even subset of at most
  ``par_max_points`` background grid points);
- working distance: log z~ = -(cumulative sum of d log s), i.e. the relative
  log-scale of the scene (image magnification by s means the camera came closer by
  the factor 1/s for a fronto-parallel surface), low-passed by a zero-phase
  Butterworth filter at ``depth_cutoff_hz`` (2.5 Hz); z~ = exp(log z~) is relative
  (1 at the first frame).  The paper's Surgical-DINO depth is not available here;
  this flow-scale cue measures the same thing up to a constant factor, which is why
  the evaluation scales it to the truth by a per-bag median ratio;
- contrastive deformation S_def = median |residual flow| in the disk of radius r_act
  around an instrument tip (tissue only: the dilated masks of all instruments are
  excluded) divided by
  (median |residual flow| of the distal background + eps), where the residual is the
  flow minus the fitted camera motion, so camera ego-motion and zoom cancel.  It is
  Savitzky-Golay filtered; frames without a tip have S_def = 0.  Tips: the tracked one
  and up to ``max_tips`` - 1 other instruments among the tracker's candidates
  (``detect_candidates``: the tracker follows one instrument, but the second
  instrument's counter-traction is an interaction too); S_def is the maximum over them.
- per instrument: ``InstrumentTracker`` (lapcam_nodes/core/instruments.py, the class the
  tracker node publishes from) gives up to two instruments with identities (left / right,
  by the side their shaft enters from) from the same candidates; each gets its own tip
  track, speed and S_def (``inst_*``, n x 2, column 0 left, 1 right): the identity of each
  interaction event, and per-instrument detection (``interaction.per_instrument``, off by
  default: docs/events.md).

Hard cuts (mean |grey difference| above ``cut_grey_diff``) and frames whose
background is too small or too incoherent for the fit give no motion (0 increments,
``motion_ok`` False).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np
from scipy.signal import butter, filtfilt, savgol_filter

from lapcam_nodes.core import npstats
from lapcam_nodes.core.instruments import IDS, InstrumentTracker
from lapcam_nodes.core.tool_tracker import ToolTipTracker
from lapcam_nodes.core.view_quality import FrameAnalysis, ViewQualityMonitor

from .camera_motion import fit_similarity, model_flow
from .params import SignalParams

__all__ = ["Signals", "SignalExtractor", "extract_signals", "savgol", "lowpass", "tissue_colour"]

_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
            "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


@dataclass
class Signals:
    """One value per frame (index i); motion quantities are from frame i-1 to i."""

    t: np.ndarray                 # s, relative to the first frame
    t0: float                     # absolute time of the first frame (s)
    input_size: tuple[int, int]   # (w, h) of the recorded frames
    work_size: tuple[int, int]    # (w, h) at the working resolution
    # tool
    tip_visible: np.ndarray
    tip_u: np.ndarray             # working px (NaN when not visible)
    tip_v: np.ndarray
    tip_conf: np.ndarray
    tip_speed: np.ndarray         # working px / s (0 where no tool)
    tip_acc: np.ndarray           # working px / s^2
    # deformation
    sdef_raw: np.ndarray          # ratio per frame (NaN: unknown)
    sdef: np.ndarray              # Savitzky-Golay filtered, >= 0
    sdef_near: np.ndarray         # median residual near the tip (px / frame)
    sdef_ref: np.ndarray          # median residual of the distal background
    # camera motion
    du: np.ndarray                # background image translation (px / frame)
    dv: np.ndarray
    dlogs: np.ndarray             # log scale change (px / px / frame)
    motion_ok: np.ndarray
    inlier_frac: np.ndarray
    cut: np.ndarray
    logz_raw: np.ndarray          # -cumsum(dlogs)
    logz: np.ndarray              # low-passed
    z: np.ndarray                 # z~ = exp(logz), relative working distance
    dlogz_dt: np.ndarray          # 1 / s
    # view quality (lapcam_nodes.core.view_quality)
    focus: np.ndarray
    contrast: np.ndarray
    s_cont: np.ndarray
    cont_flag: np.ndarray         # S_cont >= tau_cont on this frame
    v_online: np.ndarray          # the online monitor's visibility (trailing baseline)
    # photometric context (not view-quality scores: used to tell a dark, withdrawn scope
    # from smoke, and as haze descriptors)
    brightness: np.ndarray = field(default_factory=lambda: np.zeros(0))   # mean grey 0..255
    saturation: np.ndarray = field(default_factory=lambda: np.zeros(0))   # mean (max-min)/max (tissue)
    dark_channel: np.ndarray = field(default_factory=lambda: np.zeros(0)) # mean 3x3-min of min(R,G,B)
    n_tips: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # instrument tips S_def looked at
    par_rho: np.ndarray = field(default_factory=lambda: np.zeros(0))      # parallax inverse depth at the
                                                                          # centre, frame i -> i+1 (1/m; NaN: none)
    par_px: np.ndarray = field(default_factory=lambda: np.zeros(0))       # the parallax it came from (px)
    par_dz: np.ndarray = field(default_factory=lambda: np.zeros(0))       # the pair's plane: change of the
                                                                          # working distance i -> i+1 (m; NaN: none)
    joint_names: tuple = ()                                               # of joint_q's columns
    # kinematic context (optional)
    joint_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joint_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    # per identified instrument (n x 2: column k is instruments.IDS[k]; 0 rows in older files)
    inst_visible: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), bool))
    inst_u: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))      # working px (NaN: unseen)
    inst_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inst_speed: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # working px / s
    inst_acc: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))    # working px / s^2
    inst_sdef_raw: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    inst_sdef: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # filtered, >= 0

    @property
    def has_instruments(self) -> bool:
        return self.inst_sdef.shape == (self.n, len(IDS))

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def fps(self) -> float:
        return float((self.n - 1) / (self.t[-1] - self.t[0])) if self.n > 1 else float("nan")

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    def save(self, path: str | Path) -> None:
        d = dataclasses.asdict(self)
        d["input_size"] = np.asarray(self.input_size)
        d["work_size"] = np.asarray(self.work_size)
        d["t0"] = np.asarray(self.t0)
        d["joint_names"] = np.asarray(list(self.joint_names), dtype=str)
        np.savez_compressed(path, **d)

    @classmethod
    def load(cls, path: str | Path) -> "Signals":
        with np.load(path) as z:
            d: dict[str, Any] = {k: z[k] for k in z.files}
        d["input_size"] = tuple(int(x) for x in d["input_size"])
        d["work_size"] = tuple(int(x) for x in d["work_size"])
        d["t0"] = float(d["t0"])
        if "joint_names" in d:
            d["joint_names"] = tuple(str(x) for x in d["joint_names"])
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def savgol(x: np.ndarray, window: int, order: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    """Savitzky-Golay with the window made odd and shrunk to fit short signals."""
    n = len(x)
    w = int(window) | 1
    w = min(w, n if n % 2 == 1 else n - 1)
    if w <= order:
        if deriv == 0:
            return np.asarray(x, float).copy()
        return np.gradient(np.asarray(x, float), delta) if n > 1 else np.zeros(n)
    return savgol_filter(np.asarray(x, float), w, order, deriv=deriv, delta=delta, mode="interp")


def lowpass(x: np.ndarray, fs: float, fc: float, order: int) -> np.ndarray:
    """Zero-phase Butterworth low-pass (offline: no lag); identity for short signals."""
    x = np.asarray(x, float)
    if len(x) < 4 or not (0 < fc < fs / 2):
        return x.copy()
    b, a = butter(order, fc / (fs / 2.0))
    pad = min(len(x) - 1, 3 * max(len(a), len(b)) * 4)
    return filtfilt(b, a, x, padlen=pad)


def _mean_u8(img: np.ndarray) -> float:
    """float(img.mean()) of a 2-D uint8 image: the sum is an exact integer either way, and
    sum / size is the division NumPy's mean does, so the value is bit-identical."""
    return float(cv2.sumElems(img)[0]) / img.size


_ELLIPSES: dict[int, np.ndarray] = {}
_SUBSETS: dict[tuple[int, int], np.ndarray] = {}


def _even_subset(n: int, m: int) -> np.ndarray:
    """np.linspace(0, n - 1, m).astype(int): m evenly spread indices of n (cached: n repeats)."""
    key = (n, m)
    ix = _SUBSETS.get(key)
    if ix is None:
        if len(_SUBSETS) > 4096:
            _SUBSETS.clear()
        ix = _SUBSETS[key] = np.linspace(0, n - 1, m).astype(int)
    return ix


def tissue_colour(cell_rgb: np.ndarray, dark_level: float, tool: np.ndarray | None = None) -> tuple[float, float]:
    """(saturation, dark channel) of the lit tissue: mean chroma (max - min) / max and the mean
    3x3-eroded min(R, G, B) over the lit cells of the monitor's colour grid, leaving out the cells
    of the instruments (``tool``: a mask of the grid's cells, raveled or not) while any tissue is
    left: their grey metal is not haze, and two instruments in view would read as a veil."""
    smx, smn = npstats.channel_max(cell_rgb), npstats.channel_min(cell_rgb)
    lit = smx > dark_level
    if tool is not None and np.size(tool) == lit.size:
        tissue = lit & ~np.asarray(tool, bool).reshape(lit.shape)
        if tissue.any():
            lit = tissue
    if not lit.any():
        return 0.0, 0.0
    sat = float(((smx - smn) / (smx + 1.0))[lit].mean())
    dch = float(cv2.erode(smn, np.ones((3, 3), np.uint8))[lit].mean())
    return sat, dch


def _ellipse(k: int) -> np.ndarray:
    e = _ELLIPSES.get(k)
    if e is None:
        e = _ELLIPSES[k] = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    return e


def _fill_nan(x: np.ndarray, fill: float = 0.0) -> np.ndarray:
    x = np.asarray(x, float).copy()
    good = np.isfinite(x)
    if not good.any():
        x[:] = fill
        return x
    idx = np.arange(len(x))
    x[~good] = np.interp(idx[~good], idx[good], x[good])
    return x


def _tip_kinematics(t: np.ndarray, u: np.ndarray, v: np.ndarray, vis: np.ndarray, sgw: int, order: int,
                    max_gap_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(visible with short dropouts bridged, speed, acceleration) of a tip track: a
    Savitzky-Golay fit within each visible run."""
    from .intervals import runs

    n = t.size
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0 / 30.0
    vis_f = vis.copy()
    for i0, i1 in runs(~vis):
        if i0 > 0 and i1 < n and (t[i1] - t[i0 - 1]) <= max_gap_s + dt:
            vis_f[i0:i1] = True
    speed = np.zeros(n)
    acc = np.zeros(n)
    for i0, i1 in runs(vis_f):
        if i1 - i0 < 3:
            continue
        seg = slice(i0, i1)
        uu, vv = _fill_nan(u[seg]), _fill_nan(v[seg])
        su = savgol(uu, sgw, order, deriv=1, delta=dt)
        sv = savgol(vv, sgw, order, deriv=1, delta=dt)
        speed[seg] = np.hypot(su, sv)
        au = savgol(uu, sgw, order, deriv=2, delta=dt) if sgw > 3 else np.gradient(su, dt)
        av = savgol(vv, sgw, order, deriv=2, delta=dt) if sgw > 3 else np.gradient(sv, dt)
        acc[seg] = np.hypot(au, av)
    return vis_f, speed, acc


class SignalExtractor:
    """Streaming per-frame signal extraction (one recording, frames in time order)."""

    def __init__(self, params: SignalParams | None = None) -> None:
        self.p = params or SignalParams()
        if self.p.flow_preset not in _PRESETS:
            raise ValueError(f"flow_preset must be one of {sorted(_PRESETS)}")
        vq = self.p.view_quality
        if (self.p.grid_px, self.p.work_short_side) != (vq.map_cell_px, vq.work_short_side):
            raise ValueError("grid_px and work_short_side must equal view_quality's map_cell_px and "
                             "work_short_side (the flow grid uses the monitor's maps)")
        self.tracker = ToolTipTracker(self.p.tracker)
        self.instruments = InstrumentTracker(self.p.instruments)
        self.monitor = ViewQualityMonitor(self.p.view_quality)
        self._dis = cv2.DISOpticalFlow_create(_PRESETS[self.p.flow_preset])
        self._rows: list[tuple] = []
        self._inst_rows: list[tuple] = []
        self._prev: dict[str, Any] | None = None
        self._grid: dict[str, Any] | None = None
        self._t_last: float | None = None
        self.input_size: tuple[int, int] | None = None
        self.work_size: tuple[int, int] | None = None
        self._joint_t: list[float] = []
        self._joint_q: list[np.ndarray] = []
        self._joint_names: list[str] | None = None
        self._K_in: np.ndarray | None = None
        self._poses = None           # PoseSource, set up at the first frame when possible
        self._K_work: np.ndarray | None = None
        self.parallax_off = ""       # why parallax depth is not measured ("" = it is)

    # ------------------------------------------------------------------ helpers
    def _to_work(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        s = self.p.work_short_side / min(h, w)
        size = (max(1, int(round(w * s))), max(1, int(round(h * s))))
        if size == (w, h):
            return np.ascontiguousarray(rgb)
        return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)

    def _setup_grid(self, W: int, H: int) -> None:
        """The flow grid: the centres of the view-quality map cells (``grid_px`` =
        ``map_cell_px``), so the monitor's field-of-view and texture maps are its masks."""
        g = self.p.grid_px
        xs = g / 2.0 + g * np.arange(W // g, dtype=np.float32)
        ys = g / 2.0 + g * np.arange(H // g, dtype=np.float32)
        gx, gy = np.meshgrid(xs, ys)
        b = self.p.border_px
        border = (gx < b) | (gy < b) | (gx > W - 1 - b) | (gy > H - 1 - b)
        self._grid = {"gx": gx.ravel(), "gy": gy.ravel(), "ix": gx.astype(int).ravel(),
                      "iy": gy.astype(int).ravel(), "border": border.ravel(), "shape": gx.shape,
                      "pts": np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)}

    def _at_grid(self, img: np.ndarray) -> np.ndarray:
        """img (H x W or H x W x C) at the grid points: (n,) or (n, C).  The grid is
        regular: a strided view."""
        g, (h, w) = self.p.grid_px, self._grid["shape"]
        v = img[g // 2::g, g // 2::g][:h, :w]
        return v.reshape(h * w, *img.shape[2:])

    def _frame_maps(self, a: FrameAnalysis, contours: list) -> dict[str, Any]:
        """Grid masks of one frame from the view-quality analysis ``a`` of the working image
        (its maps are on this grid: computed once for both): field of view (eroded),
        texture, tool."""
        p, G = self.p, self._grid
        H, W = self.work_size[1], self.work_size[0]
        fov_g = a.roi.ravel() & ~G["border"]
        e_g = a.texture.ravel()
        ref = float(npstats.percentile(e_g[fov_g], 75)) if fov_g.any() else 0.0
        tex_g = e_g > p.texture_ratio * ref if ref > 0 else np.zeros_like(fov_g)
        tool = np.zeros((H, W), np.uint8)
        polys = [np.round(c).astype(np.int32).reshape(-1, 1, 2) for c in contours if c is not None and len(c) >= 3]
        if polys:
            cv2.fillPoly(tool, polys, 1)
            if p.tool_dilate_px > 0:
                # dilated inside the polygons' bounding box grown by the radius only (the same
                # mask: nothing farther from a polygon can be reached)
                k = 2 * p.tool_dilate_px + 1
                x0, y0, bw, bh = cv2.boundingRect(tool)
                if bw > 0 and bh > 0:
                    r = p.tool_dilate_px
                    xa, ya = max(0, x0 - r), max(0, y0 - r)
                    xb, yb = min(W, x0 + bw + r), min(H, y0 + bh + r)
                    tool[ya:yb, xa:xb] = cv2.dilate(tool[ya:yb, xa:xb], _ellipse(k))
        tool_g = self._at_grid(tool).astype(bool)
        return {"fov": fov_g, "tex": tex_g, "tool": tool_g}

    # ------------------------------------------------------------------ API
    def add_joint_state(self, t: float, q: Iterable[float], names: Sequence[str] | None = None) -> None:
        """Joint positions at time t (in time order with the frames: the pose of a frame is
        the latest joint state at or before it)."""
        self._joint_t.append(float(t))
        self._joint_q.append(np.asarray(list(q), float))
        if names is not None and self._joint_names is None:
            self._joint_names = list(names)

    def set_camera_info(self, K: Sequence[float]) -> None:
        """The pinhole K (3x3 or 9 values) of the recorded frames (for kinematic depth)."""
        if self._K_in is None:
            self._K_in = np.asarray(K, float).reshape(3, 3)

    def _camera_pose(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(R, p) of the camera at frame time t from the latest joint state, or None."""
        p = self.p
        if not p.parallax or self.parallax_off or self._K_in is None or not self._joint_q:
            return None
        if self._poses is None:
            try:
                from .kinematic_depth import pose_source, scale_K

                names = self._joint_names or [f"joint{k}" for k in range(1, self._joint_q[-1].size + 1)]
                self._poses = pose_source(p.urdf_path or None, names)
                self._K_work = scale_K(self._K_in, self.input_size, self.work_size)
            except (ValueError, OSError, RuntimeError, ImportError) as exc:
                self.parallax_off = f"parallax depth off: {exc}"
                return None
        if t - self._joint_t[-1] > 0.1 or not np.isfinite(self._joint_q[-1]).all():
            return None                                   # no recent, valid joint state
        try:
            return self._poses.pose(self._joint_q[-1])
        except (ValueError, RuntimeError) as exc:        # joints that do not fit the URDF
            self.parallax_off = f"parallax depth off: {exc}"
            return None

    def _parallax(self, prev: dict[str, Any], pose: tuple | None, fl: np.ndarray, bg: np.ndarray):
        from .kinematic_depth import ParallaxFit, plane_parallax

        if pose is None or prev.get("pose") is None:
            return ParallaxFit()
        (R1, p1), (R2, p2) = prev["pose"], pose
        G, p, K = self._grid, self.p, self._K_work
        if G.get("par_w") is None:     # the centre weights of the grid points (fixed per recording)
            d2 = (G["gx"] - K[0, 2]) ** 2 + (G["gy"] - K[1, 2]) ** 2
            G["par_w"] = np.exp(-0.5 * d2 / p.par_centre_sigma_px ** 2)
        sel = np.flatnonzero(bg)
        if 0 < p.par_max_points < sel.size:   # an even subset of the background (3 parameters)
            sel = sel[_even_subset(sel.size, p.par_max_points)]
        return plane_parallax(G["pts"][sel], fl[sel], K, R2.T @ R1, R2.T @ (p1 - p2), G["par_w"][sel],
                              p.par_min_points, p.par_min_px, p.par_trim_px)

    def update(self, t: float, rgb: np.ndarray) -> None:
        """One frame at time ``t`` (s): H x W x 3 uint8 RGB."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"frame time must be finite, got {t}")
        if self._t_last is not None and t <= self._t_last:
            raise ValueError(f"frame times must increase ({t} after {self._t_last})")
        if not (isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[2] == 3 and rgb.dtype == np.uint8):
            raise ValueError("frames must be H x W x 3 uint8 RGB arrays")
        p = self.p
        if self.input_size is None:
            self.input_size = (int(rgb.shape[1]), int(rgb.shape[0]))
        elif self.input_size != (int(rgb.shape[1]), int(rgb.shape[0])):
            raise ValueError(f"frame size changed from {self.input_size} to {rgb.shape[1]}x{rgb.shape[0]}")
        self._t_last = t
        work = self._to_work(rgb)
        H, W = work.shape[:2]
        if self._grid is None:
            self.work_size = (W, H)
            self._setup_grid(W, H)
        grey = cv2.cvtColor(work, cv2.COLOR_RGB2GRAY)
        if p.tracker_on_input:
            # the tracker resizes to its own working size (long side 320 px): from the recorded
            # frame, not from the working image (one resampling, not two); its pixels -> working px
            det = self.tracker.update(rgb, t)
            sx, sy = W / rgb.shape[1], H / rgb.shape[0]
            track_w = rgb.shape[1]
        else:
            det = self.tracker.update(work, t)
            sx = sy = 1.0
            track_w = W
        # the tracker's own candidates of this frame (one detection pass, not two)
        others = [c for c in self.tracker.last_candidates if c.visible] if p.max_tips > 1 else []
        tips: list[tuple[float, float]] = [(det.u * sx, det.v * sy)] if det.visible else []
        contours = [det.contour * [sx, sy]] if det.visible and det.contour is not None else []
        for c in others:
            contours.append(c.contour * [sx, sy])
            cu, cv = c.u * sx, c.v * sy
            if len(tips) < p.max_tips and all(math.hypot(cu - u, cv - v) > p.tip_merge_px for u, v in tips):
                tips.append((cu, cv))
        inst_tips: list[tuple[float, float] | None] = [None] * len(IDS)
        for inst in self.instruments.update(t, self.tracker.last_candidates, track_w):
            if inst.visible:
                inst_tips[IDS.index(inst.id)] = (inst.u * sx, inst.v * sy)
        inst_sdef = [float("nan")] * len(IDS)
        vs = self.monitor.update(work, t)
        a = self.monitor.last_analysis
        maps = self._frame_maps(a, contours)
        maps["grey"] = grey

        du = dv = dlogs = 0.0
        ok = False
        inl = 0.0
        cut = False
        s_raw = near = ref = float("nan")
        # the monitor's mean colour per map cell
        sat, dch = tissue_colour(a.cell_rgb, p.fov_dark_level, maps["tool"])
        bright = _mean_u8(grey)
        prev = self._prev
        pose = self._camera_pose(t)
        par_rho, par_px, par_dz = float("nan"), 0.0, float("nan")
        if prev is not None:
            diff = _mean_u8(cv2.absdiff(prev["grey"], grey))
            cut = diff > p.cut_grey_diff
            if not cut:
                flow = self._dis.calc(prev["grey"], grey, None)
                G = self._grid
                fl = self._at_grid(flow)
                fov = prev["fov"] & maps["fov"]
                tool = prev["tool"] | maps["tool"]
                bg = fov & ~tool & prev["tex"]
                idx = np.flatnonzero(bg)
                if idx.size > p.max_fit_points:      # an even subset is plenty for 4 parameters
                    idx = idx[_even_subset(idx.size, p.max_fit_points)]
                pf = self._parallax(prev, pose, fl, bg)
                par_rho, par_px, par_dz = pf.rho, pf.parallax_px, pf.dz_next
                fit = fit_similarity(G["pts"][idx], fl[idx], (W / 2.0, H / 2.0), p.ransac_thresh_px,
                                     p.min_bg_points, p.min_inlier_frac, p.max_scale_step)
                if fit.ok:
                    ok = True
                    du, dv, dlogs, inl = fit.du, fit.dv, fit.dlogs, fit.inlier_frac
                    res = fl - model_flow(fit, G["pts"])
                    if tips or any(inst_tips):
                        mag = np.hypot(res[:, 0], res[:, 1])
                        tissue = fov & ~tool & prev["tex"]

                        def sdef_at(tu: float, tv: float) -> tuple[float, float, float] | None:
                            d = np.hypot(G["gx"] - tu, G["gy"] - tv)
                            nm = tissue & (d <= p.r_act_px)
                            rm = bg & (d >= p.r_ref_min_px)
                            if nm.sum() < p.min_near_points or rm.sum() < p.min_near_points:
                                return None
                            nr, rf = float(npstats.median(mag[nm])), float(npstats.median(mag[rm]))
                            return nr / (rf + p.sdef_eps_px), nr, rf

                        at_tips = [sdef_at(tu, tv) for tu, tv in tips]
                        for r in at_tips:
                            if r is not None and not (r[0] <= s_raw):   # max over the tips (NaN-safe)
                                s_raw, near, ref = r
                        for k, tip in enumerate(inst_tips):
                            if tip is None:
                                continue
                            # an instrument's tip is almost always one of the tips above: reuse
                            same = [r for (tu, tv), r in zip(tips, at_tips)
                                    if math.hypot(tip[0] - tu, tip[1] - tv) <= p.tip_merge_px]
                            r = same[0] if same else sdef_at(*tip)
                            inst_sdef[k] = r[0] if r is not None else float("nan")
        if not tips:
            s_raw, near = 0.0, 0.0
        maps["pose"] = pose
        self._prev = maps
        self._rows.append((t, det.visible, det.u * sx if det.visible else np.nan,
                           det.v * sy if det.visible else np.nan, det.confidence,
                           s_raw, near, ref, du, dv, dlogs, ok, inl, cut,
                           vs.focus, vs.contrast, vs.contamination, vs.contaminated, vs.visibility,
                           bright, sat, dch, len(tips), par_rho, par_px, par_dz))
        self._inst_rows.append(tuple(x for k, tip in enumerate(inst_tips) for x in (
            tip is not None, tip[0] if tip else np.nan, tip[1] if tip else np.nan,
            inst_sdef[k] if tip else 0.0)))

    def finish(self) -> Signals:
        if not self._rows:
            raise ValueError("no frames")
        p = self.p
        cols = list(zip(*self._rows))
        a = lambda i, dt=float: np.asarray(cols[i], dtype=dt)  # noqa: E731
        t_abs = a(0)
        t0 = float(t_abs[0])
        t = t_abs - t0
        n = len(t)
        dt = float(np.median(np.diff(t))) if n > 1 else 1.0 / 30.0
        fs = 1.0 / dt
        sgw = max(3, int(round(p.sg_window_s * fs)))
        vis = a(1, bool)
        u, v = a(2), a(3)
        vis_f, speed, acc = _tip_kinematics(t, u, v, vis, sgw, p.sg_order, p.tip_max_gap_s)
        s_raw = a(5)
        sdef = np.clip(savgol(_fill_nan(np.where(vis_f, s_raw, 0.0)), sgw, p.sg_order), 0.0, None)
        du, dv, dlogs = a(8), a(9), a(10)
        ok = a(11, bool)
        if p.motion_smooth_s > 0:
            k = max(1, int(round(p.motion_smooth_s * fs)))
            ker = np.ones(k) / k
            du, dv = np.convolve(du, ker, "same"), np.convolve(dv, ker, "same")
        logz_raw = -np.cumsum(np.where(ok, dlogs, 0.0))
        logz = lowpass(logz_raw, fs, p.depth_cutoff_hz, p.depth_filter_order)
        # a pair's parallax describes its first frame: row i measured i-1 -> i
        par_rho = np.append(a(23)[1:], np.nan)
        par_px = np.append(a(24)[1:], 0.0)
        par_dz = np.append(a(25)[1:], np.nan)
        rate = np.gradient(logz, t) if n > 1 else np.zeros(n)
        jt = np.asarray(self._joint_t, float) - t0
        jq = np.vstack(self._joint_q) if self._joint_q and len({q.size for q in self._joint_q}) == 1 \
            else np.zeros((0, 0))
        if jq.size == 0:
            jt = np.zeros(0)
        ir = np.asarray(self._inst_rows, float).reshape(n, len(IDS), 4)
        i_vis = ir[:, :, 0] > 0.5
        i_u, i_v, i_sraw = ir[:, :, 1], ir[:, :, 2], ir[:, :, 3]
        i_speed, i_acc, i_sdef = np.zeros((n, len(IDS))), np.zeros((n, len(IDS))), np.zeros((n, len(IDS)))
        for k in range(len(IDS)):
            vf, i_speed[:, k], i_acc[:, k] = _tip_kinematics(t, i_u[:, k], i_v[:, k], i_vis[:, k], sgw,
                                                             p.sg_order, p.tip_max_gap_s)
            i_sdef[:, k] = np.clip(savgol(_fill_nan(np.where(vf, i_sraw[:, k], 0.0)), sgw, p.sg_order), 0.0, None)
        return Signals(
            t=t, t0=t0, input_size=self.input_size or (0, 0), work_size=self.work_size or (0, 0),
            tip_visible=vis, tip_u=u, tip_v=v, tip_conf=a(4), tip_speed=speed, tip_acc=acc,
            sdef_raw=s_raw, sdef=sdef, sdef_near=a(6), sdef_ref=a(7),
            du=du, dv=dv, dlogs=dlogs, motion_ok=ok, inlier_frac=a(12), cut=a(13, bool),
            logz_raw=logz_raw, logz=logz, z=np.exp(logz), dlogz_dt=rate,
            focus=a(14), contrast=a(15), s_cont=a(16), cont_flag=a(17, bool), v_online=a(18),
            brightness=a(19), saturation=a(20), dark_channel=a(21), n_tips=a(22, int),
            par_rho=par_rho, par_px=par_px, par_dz=par_dz,
            joint_names=tuple(self._joint_names or ()),
            joint_t=jt, joint_q=jq,
            inst_visible=i_vis, inst_u=i_u, inst_v=i_v, inst_speed=i_speed, inst_acc=i_acc,
            inst_sdef_raw=i_sraw, inst_sdef=i_sdef)


def extract_signals(frames: Iterable[tuple[float, np.ndarray]], params: SignalParams | None = None) -> Signals:
    """Signals of a sequence of (t, rgb) frames."""
    ex = SignalExtractor(params)
    for t, rgb in frames:
        ex.update(t, rgb)
    return ex.finish()
