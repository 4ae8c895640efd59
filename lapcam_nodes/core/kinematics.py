"""Scope kinematics on Pinocchio: the quantities one control cycle needs, computed once.

Why a class with cached attributes: the IBVS-RCM law and the QP safety filter both
need p_i, p_{i+1}, their Jacobians and the camera Jacobian at the same q. `update(q)`
runs the forward kinematics and the joint Jacobians a single time
(`computeJointJacobians` does both) and then only reads frame Jacobians out of the
cache, so nothing is computed twice per cycle.

Conventions (docs/CONTRACTS.md, Appendix B of the paper):
  p_base (p_i), p_tip (p_{i+1})  positions in the world (robot base) frame
  J_base, J_tip                  3xn linear Jacobians, world-aligned axes
  T_cam                          4x4 pose of `camera_optical` in the world
  J_cam                          6xn, the camera twist [v; omega] expressed in the
                                 camera frame (the paper's J_c), v = velocity of the
                                 camera origin
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from lapcam_nodes.core.params import resolve_path
from lapcam_nodes.description import DEFAULT_URDF

_LWA, _LOCAL = pin.LOCAL_WORLD_ALIGNED, pin.LOCAL


class ScopeKinematics:
    """Forward kinematics and Jacobians of the arm + rigid scope.

    joint_names: the order of q. None means the URDF's actuated joints in model
    order. Joints of the model that are not named are locked at 0 (a reduced
    model), so a URDF with extra joints still gives an n = len(joint_names) model.
    """

    def __init__(self, urdf_path: str | Path = DEFAULT_URDF, joint_names: Sequence[str] | None = None,
                 base_frame: str = "scope_base", tip_frame: str = "scope_tip",
                 camera_frame: str = "camera_optical"):
        path = resolve_path(urdf_path)
        model = pin.buildModelFromUrdf(str(path))
        model_joints = [model.names[i] for i in range(1, model.njoints)]
        if joint_names is not None:
            joint_names = list(joint_names)
            unknown = [j for j in joint_names if j not in model_joints]
            if unknown:
                raise ValueError(f"joints {unknown} not in {path.name} (has {model_joints})")
            lock = [model.getJointId(j) for j in model_joints if j not in joint_names]
            if lock:
                model = pin.buildReducedModel(model, lock, pin.neutral(model))
                model_joints = [model.names[i] for i in range(1, model.njoints)]
        else:
            joint_names = model_joints
        if model.nq != model.nv or model.nq != len(model_joints):
            raise ValueError("only 1-DoF revolute/prismatic joints are supported (nq == nv == joints)")
        self.model = model
        self.data = model.createData()
        self.joint_names: list[str] = list(joint_names)
        self.n_joints: int = model.nq
        # perm[k] = index in the model's q of the user's joint k
        self._perm = np.array([model.idx_qs[model.getJointId(j)] for j in self.joint_names])
        self._identity = bool(np.all(self._perm == np.arange(self.n_joints)))
        self._q_model = np.zeros(self.n_joints)

        for f in (base_frame, tip_frame, camera_frame):
            if not model.existFrame(f):
                raise ValueError(f"frame {f!r} not in {path.name}")
        self._fid_base = model.getFrameId(base_frame)
        self._fid_tip = model.getFrameId(tip_frame)
        self._fid_cam = model.getFrameId(camera_frame)

        # Limits in the user's joint order.
        self.lower: np.ndarray = np.array(model.lowerPositionLimit)[self._perm]
        self.upper: np.ndarray = np.array(model.upperPositionLimit)[self._perm]
        self.velocity: np.ndarray = np.array(model.velocityLimit)[self._perm]

        n = self.n_joints
        self.q = np.full(n, np.nan)
        self.p_base = np.full(3, np.nan)
        self.p_tip = np.full(3, np.nan)
        self.T_cam = np.full((4, 4), np.nan)
        self.J_base = np.full((3, n), np.nan)
        self.J_tip = np.full((3, n), np.nan)
        self.J_cam = np.full((6, n), np.nan)

    @property
    def R_cam(self) -> np.ndarray:
        return self.T_cam[:3, :3]

    @property
    def p_cam(self) -> np.ndarray:
        return self.T_cam[:3, 3]

    def update(self, q) -> None:
        """Everything for one cycle at q (user joint order): FK + frame Jacobians, once.

        Only the three frames used are placed (`updateFramePlacement`, not all of the model's
        frames), and their placements are read from the returned SE3, not through data.oMf
        (each oMf access builds a Python object: it was most of this call's time)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f"q must have shape ({self.n_joints},), got {q.shape}")
        if self._identity:
            qm = q
        else:
            qm = self._q_model
            qm[self._perm] = q
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, qm)  # forward kinematics + all joint Jacobians
        M_b = pin.updateFramePlacement(m, d, self._fid_base)
        M_t = pin.updateFramePlacement(m, d, self._fid_tip)
        M_c = pin.updateFramePlacement(m, d, self._fid_cam)
        J_b = pin.getFrameJacobian(m, d, self._fid_base, _LWA)
        J_t = pin.getFrameJacobian(m, d, self._fid_tip, _LWA)
        J_c = pin.getFrameJacobian(m, d, self._fid_cam, _LOCAL)
        if not self._identity:
            J_b, J_t, J_c = J_b[:, self._perm], J_t[:, self._perm], J_c[:, self._perm]
        self.q = q.copy()
        self.p_base = M_b.translation
        self.p_tip = M_t.translation
        self.T_cam = M_c.homogeneous
        self.J_base = J_b[:3]
        self.J_tip = J_t[:3]
        self.J_cam = J_c
