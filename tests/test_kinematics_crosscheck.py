"""Pinocchio and pybullet must agree on the scope kinematics.

Why: the controller computes Jacobians with Pinocchio while the simulator moves and
renders with pybullet; any disagreement would show up as an RCM drift or a visual
servoing error that is really a modelling bug.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from lapcam_nodes.description import JOINT_NAMES, joint_limits
from sim.world import REPO_ROOT

URDFS = ["lapcam_nodes/description/urdf/er7pro_scope.urdf", "lapcam_nodes/description/urdf/er7pro_scope_30deg.urdf"]
FRAMES = ["scope_base", "scope_tip", "camera_optical"]
N_CONFIGS = 60
TOL = 1e-9


@pytest.fixture(scope="module", params=URDFS)
def models(request):
    path = str(REPO_ROOT / request.param)
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(path, useFixedBase=True, physicsClientId=cid)
    links, joints = {}, {}
    for j in range(pb.getNumJoints(body, physicsClientId=cid)):
        info = pb.getJointInfo(body, j, physicsClientId=cid)
        links[info[12].decode()] = j
        joints[info[1].decode()] = j
    yield model, data, cid, body, links, joints
    pb.disconnect(cid)


def _random_q(rng: np.random.Generator) -> np.ndarray:
    lo, hi, _ = joint_limits()
    return rng.uniform(np.array(lo), np.array(hi))


@pytest.mark.timeout(60)
def test_joint_order_and_limits_agree(models):
    model, _, cid, body, _, joints = models
    assert [model.names[i] for i in range(1, model.njoints)] == list(JOINT_NAMES)
    assert model.nq == model.nv == 7
    for k, name in enumerate(JOINT_NAMES):
        info = pb.getJointInfo(body, joints[name], physicsClientId=cid)
        assert info[8] == pytest.approx(model.lowerPositionLimit[k], abs=1e-12)
        assert info[9] == pytest.approx(model.upperPositionLimit[k], abs=1e-12)
        assert info[11] == pytest.approx(model.velocityLimit[k], abs=1e-12)


@pytest.mark.timeout(120)
def test_frames_and_jacobians_agree(models):
    model, data, cid, body, links, joints = models
    rng = np.random.default_rng(1234)
    idx = [joints[n] for n in JOINT_NAMES]
    fids = {f: model.getFrameId(f, pin.BODY) for f in FRAMES}
    worst_p = worst_R = worst_J = 0.0
    for _ in range(N_CONFIGS):
        q = _random_q(rng)
        for j, v in zip(idx, q):
            pb.resetJointState(body, j, float(v), physicsClientId=cid)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        for f in FRAMES:
            st = pb.getLinkState(body, links[f], computeForwardKinematics=True, physicsClientId=cid)
            # st[0]/st[1] (inertial frame = link frame in our URDF) come back in double
            # precision; st[4]/st[5] (URDF link frame) are rounded to float (~5e-8 m).
            p_pb = np.array(st[0])
            R_pb = np.array(pb.getMatrixFromQuaternion(st[1])).reshape(3, 3)
            assert np.abs(np.array(st[4]) - p_pb).max() < 1e-6  # same frame
            M = data.oMf[fids[f]]
            worst_p = max(worst_p, np.abs(p_pb - M.translation).max())
            worst_R = max(worst_R, np.abs(R_pb - M.rotation).max())
            lin, ang = pb.calculateJacobian(body, links[f], [0.0, 0.0, 0.0], q.tolist(), [0.0] * 7, [0.0] * 7,
                                            physicsClientId=cid)
            J_pb = np.vstack([np.array(lin), np.array(ang)])
            J_pin = pin.getFrameJacobian(model, data, fids[f], pin.LOCAL_WORLD_ALIGNED)
            worst_J = max(worst_J, np.abs(J_pb - J_pin).max())
    print(f"\nworst |dp| {worst_p:.2e} m, |dR| {worst_R:.2e}, |dJ| {worst_J:.2e} over {N_CONFIGS} configs")
    assert worst_p < TOL
    assert worst_J < TOL
    assert worst_R < TOL


@pytest.mark.timeout(60)
def test_camera_axis_tilt(models):
    """camera_optical is the scope tip rotated by the view angle about x (0 or 30 deg)."""
    model, data, *_ = models
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    tip = data.oMf[model.getFrameId("scope_tip", pin.BODY)]
    cam = data.oMf[model.getFrameId("camera_optical", pin.BODY)]
    assert np.allclose(tip.translation, cam.translation, atol=1e-12)
    rel = tip.rotation.T @ cam.rotation
    ang = np.degrees(np.arctan2(rel[2, 1], rel[1, 1]))
    assert np.allclose(rel[:, 0], [1, 0, 0], atol=1e-12)
    assert ang == pytest.approx(0.0, abs=1e-9) or ang == pytest.approx(30.0, abs=1e-7)
