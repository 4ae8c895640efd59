"""Every parameter of the offline event parser, in one dataclass (``EventParams``).

Pixel sizes are *working* pixels: every frame is first resized so that its short
side is ``SignalParams.work_short_side`` (256) px, the resolution at which the
view-quality signals of ``lapcam_nodes.core.view_quality`` are defined too.  The
paper's r_act = 60 px at a 512 px short side is therefore 30 px here.  Times are in
seconds (never frames), so the values hold at any frame rate.

Values marked "paper" are Section III-A's; the detector thresholds are tuned on the
eight simulated tuning procedures only (seeds 0-7, ``python -m offline.events tune``,
then T_min kept at the paper's 0.6 s and the haze weight held at 0.7 so that F and C
stay in the visibility score; see docs/events.md).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from lapcam_nodes.core.params import from_nested
from lapcam_nodes.core.instruments import InstrumentParams
from lapcam_nodes.core.tool_tracker import TrackerParams
from lapcam_nodes.core.view_quality import ViewQualityParams

__all__ = [
    "SignalParams",
    "InteractionParams",
    "DepthParams",
    "VisibilityParams",
    "ContaminationParams",
    "RepresentationParams",
    "EventParams",
]


@dataclass
class SignalParams:
    """Per-frame signal extraction (signals.py, camera_motion.py)."""

    work_short_side: int = 256          # px; working resolution (short side)
    flow_preset: str = "fast"           # DIS optical flow preset: ultrafast | fast | medium
    tracker_on_input: bool = False      # True: the tool tracker sees the recorded frame (resized once, to its
                                        # own long side of 320 px) instead of the working image (resized twice):
                                        # ~1 ms a frame faster, but held-out interaction F1 drops (issue 14)
    grid_px: int = 4                    # flow sampled on a grid with this pitch (= view_quality.map_cell_px)
    border_px: int = 8                  # M_border: image border excluded from motion fitting
    fov_dark_level: float = 20.0        # max(R,G,B) of a map cell's mean colour below: outside the field stop
                                        # (brightness context; the flow uses the monitor's field of view)
    tool_dilate_px: int = 7             # M_tool = tracker contour dilated by this
    texture_ratio: float = 0.15         # grid cells with local gradient < ratio x p75: no flow used
    cut_grey_diff: float = 25.0         # mean |grey difference| above: hard cut (flow not used)
    ransac_thresh_px: float = 0.6       # inlier threshold of the similarity fit (px / frame)
    max_fit_points: int = 1200          # background points given to RANSAC (an even subset)
    min_bg_points: int = 40             # fewer valid background points: frame pair not used
    min_inlier_frac: float = 0.25       # fewer RANSAC inliers: frame pair not used
    max_scale_step: float = 0.08        # |log scale| per frame above this: fit rejected
    r_act_px: float = 60.0              # S_def near-disk radius (paper: 60 px at 512 short side;
                                        # 30 px here misses most of the simulator's press dimples)
    r_ref_min_px: float = 110.0         # R_ref: background farther than this from the tip
    sdef_eps_px: float = 0.05           # epsilon of the S_def ratio (px / frame)
    min_near_points: int = 8            # fewer tissue points in the near disk: S_def unknown
    max_tips: int = 2                   # S_def around the tracked tip and the next instrument's
    tip_merge_px: float = 20.0          # candidate tips closer than this are the same instrument
    sg_window_s: float = 0.33           # Savitzky-Golay window (S_def, tip trajectory)
    sg_order: int = 2
    tip_max_gap_s: float = 0.3          # tip dropouts shorter than this are interpolated
    urdf_path: str = ""                 # arm + scope URDF ("" = lapcam_nodes.core.kinematics default)
    parallax: bool = True               # inverse depth at the image centre from motion parallax with
                                        # camera poses from the joint states (kinematic_depth.py)
    par_centre_sigma_px: float = 160.0  # the plane fit weights points by a Gaussian of this radius
                                        # (wide: the instrument the camera follows sits at the centre)
    par_min_points: int = 60            # fewer background points kept: no measurement
    par_max_points: int = 1200          # the plane is fitted to an even subset of this many background
                                        # points (0: all, about 4000 at 341x256)
    par_min_px: float = 0.3             # less translational parallax than this (px): no measurement
    par_trim_px: float = 0.6            # residuals beyond max(this, 3 MAD) are trimmed (px)
    depth_cutoff_hz: float = 2.5        # low-pass of log z (paper: 2-3 Hz)
    depth_filter_order: int = 2         # Butterworth order (zero-phase filtfilt)
    motion_smooth_s: float = 0.0        # optional moving-average of (du, dv) (0: off)
    image_topic: str = "/camera/image_raw"
    joint_topic: str = "/joint_states"
    view_quality: ViewQualityParams = field(default_factory=ViewQualityParams)
    tracker: TrackerParams = field(default_factory=TrackerParams)
    instruments: InstrumentParams = field(default_factory=InstrumentParams)


@dataclass
class InteractionParams:
    """Interaction-driven events: the learned detector (learned_interaction.py) or the rules
    (interaction.py; their thresholds below)."""

    detector: str = "learned"           # "learned": the temporal conv net over the signals (the bundled
                                        # model, or model_path), one event per acting tool (primary /
                                        # secondary; docs/events/results.md compares it with the rules);
                                        # "rules": the thresholds below (also used for signals without
                                        # the identified instruments)
    model_path: str = ""                # "" = offline/events/models/interaction_tcn.pt
    tau_def: float = 2.0                # S_def (smoothed ratio) above: tissue response
    tau_def_exit: float = 0.8           # hysteresis: stay active down to this
    tau_p: float = 5.0                  # tip speed above (working px / s): kinematic intent
    intent_hold_s: float = 1.0          # intent stays true this long after the tip slows
    t_min_s: float = 0.6                # T_min (paper)
    energy_min: float = 2.0             # sum of S_def dt over the interval (s) above
    bridge_s: float = 0.0               # gaps up to this are bridged (tuned: 0, the exit
                                        # threshold alone bridges; press and pull are separate events)
    min_visible_frac: float = 0.5       # tip visible in at least this fraction of the interval
    nonrigid_weight: float = 2.0        # score = max(S_def, w x (1 - RANSAC inlier fraction)) while
                                        # a tip is seen: a press dimple close to the scope deforms
                                        # much of the view, which the ratio's reference also sees
    per_instrument: bool = False        # (the rules only) True: detect per identified instrument (signals inst_*: S_def
                                        # and speed at each tool's own tip; two tools' overlapping actions
                                        # are two events). False: the tracked tool, S_def = max over tips,
                                        # each event named by the instrument the tracked tool was
                                        # (tuned: per instrument F1 0.75 vs 0.79 on the tuning set)


@dataclass
class DepthParams:
    """Depth-change events (depth.py)."""

    tau_z: float = 0.05                 # |d log z / dt| above (1/s): moving along the axis
    tau_z_exit: float = 0.03            # hysteresis: the interval extends while above this
    t_min_s: float = 0.6                # T_min (paper)
    delta_min_frac: float = 0.08        # |z~(t_e) - z~(t_s)| > 0.08 median(z~) (paper)
    bridge_s: float = 0.6               # same-direction gaps up to this are bridged
    source: str = "fused"               # "fused": z from the joint states' camera poses: axial travel +
                                        # motion parallax at the centre (kinematic_depth.surface_offset_
                                        # smoother), or z = Z0 - s(t) with too few parallax measurements;
                                        # "image": the flow-scale cue alone (also the fallback when a
                                        # bag has no joint states)
    par_slope: float = 1.0              # the tissue's height under the centre changes by up to this x
                                        # the viewed point's sideways travel (smoother process noise)
    par_min_measurements: int = 30      # fewer parallax measurements: z = Z0 - s(t) (older fusion)
    par_flow_noise_px: float = 0.05     # parallax depth error: this flow error against the parallax ...
    par_rel_floor: float = 0.05         # ... plus this relative floor (kinematic_depth.parallax_rel_sd)
    par_dz_rel_sd: float = 0.5          # > 0: each smoother step predicted by the frame pair's fitted plane
                                        # (Signals.par_dz: relief under a pan), error this x its size ...
    par_dz_slope: float = 0.3           # ... plus this x the viewed point's sideways travel (par_slope's role)
    relief_axial_frac: float = 0.3      # a change the scope's axial travel explains less than this share of
    relief_t_min_s: float = 1.0         # ... must last this long (0: off; tuned): short dips while panning are
                                        # parallax noise more often than relief (needs joint states)


@dataclass
class VisibilityParams:
    """Visibility-degradation events (visibility.py)."""

    ref_window_s: float = 60.0          # F_ref, C_ref: percentile over a centred window this wide
    ref_percentile: float = 90.0        # of F and C (the clear-view reference)
    enter: float = 0.70                 # score (V, or V with the haze term) below: degraded
    exit: float = 0.78                  # hysteresis: degraded until the score rises above this
    t_min_s: float = 0.6                # T_min (paper)
    bridge_s: float = 0.4
    smooth_s: float = 0.2               # moving median of V before thresholds
    severe: float = 0.40                # subtype "severe" when min V below this, else "mild"
    exclude_contaminated: bool = True   # frames with a contamination event are not smoke
    haze_weight: float = 0.7            # score = V^(1-w) (Sat / Sat_ref)^w; 0: F and C only (paper)
    after_cleaning_s: float = 6.0       # frames up to this long after a cleaning withdrawal (past its fade)
                                        # or a contamination event are not smoke: the re-inserted scope's
                                        # view settles (approach, exposure) before the work resumes
    close_rel: float = 0.6              # a close-up is not smoke: an event on >= close_share of whose frames
    close_share: float = 0.5            # the parallax fit holds and puts the tissue nearer than close_rel x its
                                        # median distance (centred ref_window_s) is dropped (0: off): the
                                        # scope's light over-lights near tissue (pale, flat, desaturated, as
                                        # smoke), while smoke veils the texture the parallax fit needs
    fit_share: float = 0.9              # nor an event on >= this share of whose frames the parallax fit holds at
                                        # any distance (0: off): smoke veils the texture the fit needs


@dataclass
class ContaminationParams:
    """Lens-contamination events (contamination.py); K_w, tau_persist and tau_cont are
    the view_quality parameters (SignalParams.view_quality)."""

    t_min_s: float = 0.6
    bridge_s: float = 0.4
    use_exit_threshold: bool = True     # leave below view_quality.tau_cont_exit (hysteresis)
    onset_lag_correction: bool = True   # move t_s back by tau_persist x K_w (the causal window)
    # cleaning withdrawal: the view goes dark while the scope is out for cleaning
    dark_rel: float = 0.35              # brightness below this x the clear-view brightness: scope out
    dark_ref_window_s: float = 60.0     # clear-view brightness: median over a centred window
    min_withdrawal_s: float = 1.0       # shorter dark stretches are not a withdrawal
    link_s: float = 3.0                 # S_cont evidence up to this long before the backing-out
                                        # motion is the splatter that caused the withdrawal
    withdrawal_is_event: bool = True    # a withdrawal without S_cont evidence is still a cleaning event
    require_withdrawal: bool = True     # drop S_cont events that no withdrawal follows (tuned:
                                        # on the simulator every splatter is cleaned, and S_cont
                                        # alone also fires on dense smoke)
    fade_margin_s: float = 1.0          # fade-out / fade-in around the dark stretch (not smoke)
    haze_veto_sat: float = 0.75         # an S_cont event without a withdrawal whose median
                                        # saturation ratio is below this is smoke, not the lens
    retreat_rate: float = 0.03          # d log z~/dt above: the camera is still backing out ...
    reaction_s: float = 0.8             # ... and the splatter came this long before it started to


@dataclass
class RepresentationParams:
    """x_k and its normalisation (representation.py)."""

    zscore_eps: float = 1e-6            # std floor of the within-video z-score
    robust_lo: float = 5.0              # dataset robust scaling percentiles (paper: 5-95 %)
    robust_hi: float = 95.0
    clip: float = 3.0                   # robust-scaled values clipped to +-clip


@dataclass
class EventParams:
    """All parameters of the parser."""

    signals: SignalParams = field(default_factory=SignalParams)
    interaction: InteractionParams = field(default_factory=InteractionParams)
    depth: DepthParams = field(default_factory=DepthParams)
    visibility: VisibilityParams = field(default_factory=VisibilityParams)
    contamination: ContaminationParams = field(default_factory=ContaminationParams)
    representation: RepresentationParams = field(default_factory=RepresentationParams)

    def __post_init__(self) -> None:
        if self.interaction.detector not in ("learned", "rules"):
            raise ValueError(f"interaction.detector must be 'learned' or 'rules', not {self.interaction.detector!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> "EventParams":
        """Inverse of to_dict (unknown keys raise ValueError, missing keys keep defaults)."""
        return from_nested(cls, d)

    def replace(self, **sections: dict[str, Any]) -> "EventParams":
        """A copy with some fields of some sections changed: ``replace(depth={"tau_z": 0.2})``."""
        d = self.to_dict()
        for name, changes in sections.items():
            if name not in d:
                raise KeyError(f"unknown parameter section {name!r}")
            for k, v in changes.items():
                if k not in d[name]:
                    raise KeyError(f"unknown parameter {name}.{k}")
                d[name][k] = v
        return EventParams.from_dict(d)
