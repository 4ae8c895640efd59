"""The lens-cleaning supervisor's core: view quality + state machine + kinematics.

Wraps the pure state machine (core/cleaning.py) with what it needs: the view-quality
level of each frame (core/view_quality.py), the penetration ratio and camera pose from
the joint positions, and the joint configuration stored when a sequence starts, which
is the target the controller servos back to while restoring. Once the lens has been
wiped the monitor forgets the old contamination evidence. The node and the in-process
evaluation both use it.

Graded response to lens contamination: S_cont (the share of the view persistently
degraded) >= ``tau_report`` and below the withdrawal threshold ``tau_cont`` is reported
(``coverage``, ``contamination_report``, and the idle reason): the surgeon may ask for a
cleaning by voice; >= ``tau_cont`` the monitor's level is CONTAMINATED and, held for
``trigger_hold_s``, starts the sequence (core/cleaning.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lapcam_nodes.core import cleaning as cl
from lapcam_nodes.core.controller import penetration_ratio
from lapcam_nodes.core.kinematics import ScopeKinematics
from lapcam_nodes.core.view_quality import ViewQualityMonitor, ViewQualityParams, ViewQualitySample


@dataclass(frozen=True)
class CleaningOutput:
    state: int
    reason: str
    elapsed: float
    lambda_target: float              # NaN when not commanded
    joint_target: np.ndarray | None   # while restoring / verifying: the stored configuration
    transition: bool

    @property
    def state_name(self) -> str:
        return cl.STATE_NAMES[self.state]


class LensCleaningCore:
    def __init__(self, params: cl.CleaningParams, kinematics: ScopeKinematics, trocar,
                 quality: ViewQualityParams | None = None):
        self.sup = cl.CleaningSupervisor(params)
        self.monitor = ViewQualityMonitor(quality)
        self.level = 0
        self.kin = kinematics
        self.trocar = np.asarray(trocar, dtype=float)
        self.q_stored: np.ndarray | None = None
        self.coverage = 0.0          # S_cont of the last frame: share of the view contaminated
        self.reported = False        # coverage >= tau_report (below tau_cont: reported, no withdrawal)

    @property
    def state(self) -> int:
        return self.sup.state

    @property
    def contamination_report(self) -> str:
        """One line for the surgeon / diagnostics ('' while the lens reads clean)."""
        if not self.reported:
            return ""
        p = self.monitor.p
        act = ("cleaning" if self.coverage >= p.tau_cont
               else f"below the withdrawal threshold {100 * p.tau_cont:.0f} %: say 'clean the lens' to clean it")
        return f"lens contamination {100 * self.coverage:.0f} % of the view ({act})"

    def observe(self, rgb: np.ndarray, t: float) -> ViewQualitySample:
        """One camera frame (ValueError on a bad image, before any state changes)."""
        sample = self.monitor.update(rgb, t)
        self.level = int(sample.level)
        self.coverage = float(sample.contamination)
        self.reported = bool(sample.reported)
        return sample

    def update(self, t: float, q: np.ndarray, confirmed: bool = False) -> CleaningOutput:
        self.kin.update(q)
        lam = penetration_ratio(self.kin.p_base, self.kin.p_tip, self.trocar)
        pose = (self.kin.p_cam, pin.Quaternion(self.kin.R_cam).coeffs())  # xyzw
        prev = self.sup.state
        c = self.sup.update(t, self.level, lam, pose, bool(confirmed))
        if prev == cl.IDLE and c.state != cl.IDLE:
            self.q_stored = np.asarray(q, dtype=float).copy()
        if prev == cl.WAITING and c.state == cl.REINSERTING:
            self.monitor.lens_cleaned()
        joints = self.q_stored if c.state in (cl.RESTORING, cl.VERIFYING) else None
        lam_t = float(c.lambda_target) if c.lambda_target is not None else math.nan
        reason = c.reason
        if c.state == cl.IDLE and not c.transition and self.reported:
            reason = f"{reason}; {self.contamination_report}"
        return CleaningOutput(c.state, reason, float(c.elapsed), lam_t, joints, bool(c.transition))
