"""The arm as the controller sees it: joint positions integrated from joint-velocity commands.

Why kinematic: the real ER7 Pro is driven by joint-velocity commands through its own
controller, so the sim integrates commanded velocities (clamped to the URDF limits like a
velocity-controlled arm) instead of simulating dynamics; pybullet serves forward
kinematics only.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pybullet as pb


class Arm:
    """The URDF loaded into one pybullet client, its joint state and its limits."""

    def __init__(self, cid: int, urdf: Path, joint_names: Sequence[str], frames: Sequence[str]) -> None:
        self._cid = cid
        self.robot = pb.loadURDF(str(urdf), useFixedBase=True, physicsClientId=cid)
        joints, links = {}, {}
        for j in range(pb.getNumJoints(self.robot, physicsClientId=cid)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=cid)
            joints[info[1].decode()] = (j, info)
            links[info[12].decode()] = j
        missing = [n for n in joint_names if n not in joints]
        if missing:
            raise ValueError(f"joints {missing} not in {urdf}")
        self._jidx = [joints[n][0] for n in joint_names]
        self.lower = np.array([joints[n][1][8] for n in joint_names])
        self.upper = np.array([joints[n][1][9] for n in joint_names])
        self.velocity_limits = np.array([joints[n][1][11] for n in joint_names])
        self.link_index = links
        for name in frames:
            if name not in links:
                raise ValueError(f"frame {name!r} not in {urdf}")
        self.rejected_commands = 0
        self.saturated_commands = 0

    def reset(self, q0: Sequence[float]) -> None:
        """Start at ``q0`` (at rest); it must lie within the joint limits."""
        q0 = np.asarray(q0, float)
        if q0.shape != (len(self._jidx),):
            raise ValueError(f"initial_q has {q0.size} values, expected {len(self._jidx)}")
        if np.any(q0 < self.lower) or np.any(q0 > self.upper):
            raise ValueError("initial_q outside the joint limits")
        self.q = q0.copy()
        self.qdot = np.zeros_like(q0)
        self._write_q()

    def _write_q(self) -> None:
        for j, v in zip(self._jidx, self.q):
            pb.resetJointState(self.robot, j, float(v), physicsClientId=self._cid)

    def set_q(self, q: Sequence[float]) -> None:
        """Teleport the arm (clamped to the position limits); for tests and resets."""
        q = np.asarray(q, float).reshape(-1)
        if q.shape != self.q.shape or not np.all(np.isfinite(q)):
            raise ValueError("set_q needs finite joint positions for every joint")
        self.q = np.clip(q, self.lower, self.upper)
        self.qdot[:] = 0.0
        self._write_q()

    def step(self, dt: float, qdot_cmd: Sequence[float] | None = None) -> None:
        """Integrate one command over dt (see SimWorld.step for the rules)."""
        n = self.q.size
        if qdot_cmd is None:
            qd = np.zeros(n)
        else:
            try:
                qd = np.asarray(qdot_cmd, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                qd = np.full(1, np.nan)
            if qd.shape != (n,) or not np.all(np.isfinite(qd)):
                self.rejected_commands += 1
                qd = np.zeros(n)
        qc = np.clip(qd, -self.velocity_limits, self.velocity_limits)
        if np.any(qc != qd):
            self.saturated_commands += 1
        q_new = np.clip(self.q + qc * dt, self.lower, self.upper)
        self.qdot = (q_new - self.q) / dt if dt > 0 else np.zeros(n)
        if np.any(q_new != self.q):
            self.q = q_new
            self._write_q()

    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), quaternion xyzw (4,)) of a URDF link frame in the world.

        Reads pybullet's inertial frame (st[0], st[1]): our URDF puts every inertial
        frame at its link origin, and these come back in double precision whereas the
        link-frame fields (st[4], st[5]) are rounded to float (~5e-8 m).
        """
        st = pb.getLinkState(self.robot, self.link_index[name], computeForwardKinematics=True,
                             physicsClientId=self._cid)
        return np.array(st[0]), np.array(st[1])
