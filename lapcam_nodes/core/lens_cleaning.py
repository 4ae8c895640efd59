"""The lens-cleaning supervisor's core: state machine + kinematics + stored pose.

Wraps the pure state machine (core/cleaning.py) with what it needs from the arm:
the penetration ratio and camera pose from the joint positions, and the joint
configuration stored when a sequence starts, which is the target the controller
servos back to while restoring. The node and the offline evaluation both use it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lapcam_nodes.core import cleaning as cl
from lapcam_nodes.core.controller import penetration_ratio
from lapcam_nodes.core.kinematics import ScopeKinematics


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
    def __init__(self, params: cl.CleaningParams, kinematics: ScopeKinematics, trocar):
        self.sup = cl.CleaningSupervisor(params)
        self.kin = kinematics
        self.trocar = np.asarray(trocar, dtype=float)
        self.q_stored: np.ndarray | None = None

    @property
    def state(self) -> int:
        return self.sup.state

    def update(self, t: float, level: int, q: np.ndarray, confirmed: bool = False) -> CleaningOutput:
        self.kin.update(q)
        lam = penetration_ratio(self.kin.p_base, self.kin.p_tip, self.trocar)
        pose = (self.kin.p_cam, pin.Quaternion(self.kin.R_cam).coeffs())  # xyzw
        prev = self.sup.state
        c = self.sup.update(t, level, lam, pose, bool(confirmed))
        if prev == cl.IDLE and c.state != cl.IDLE:
            self.q_stored = np.asarray(q, dtype=float).copy()
        joints = self.q_stored if c.state in (cl.RESTORING, cl.VERIFYING) else None
        lam_t = float(c.lambda_target) if c.lambda_target is not None else math.nan
        return CleaningOutput(c.state, c.reason, float(c.elapsed), lam_t, joints, bool(c.transition))
