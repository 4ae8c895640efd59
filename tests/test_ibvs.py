"""IBVS-RCM core: interaction matrix, Jacobians and the closed loop, against independent references.

The references here are written from first principles (projection of a 3D point,
finite differences of poses/points), not from the formulas in ibvs.py.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
import yaml

from lapcam_nodes.core.ibvs import (IbvsRcmGains, IbvsRcmLaw, damped_pinv, interaction_matrix,
                                    pixel_to_normalized, rcm_jacobian, rcm_point)
from lapcam_nodes.core.kinematics import ScopeKinematics

ROOT = Path(__file__).resolve().parents[1]


def _params(name: str) -> dict:
    return yaml.safe_load((ROOT / "config" / name).read_text())["/**"]["ros__parameters"]


ROBOT = _params("robot.yaml")
CAM = _params("camera.yaml")
Q_HOME = np.array(ROBOT["initial_joint_positions"], dtype=float)
TROCAR = np.array(ROBOT["trocar_xyz"], dtype=float)
LAM0 = float(ROBOT["lambda_initial"])


def camera_K() -> np.ndarray:
    w, h = CAM["width"], CAM["height"]
    f = (h / 2.0) / np.tan(np.radians(CAM["vertical_fov_deg"]) / 2.0)
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def kin() -> ScopeKinematics:
    return ScopeKinematics(ROOT / ROBOT["urdf_path"], ROBOT["joint_names"])


# ---------------------------------------------------------------- references
def _hat(xi: np.ndarray) -> np.ndarray:
    """4x4 matrix of the twist [v; omega] (se(3))."""
    v, w = xi[:3], xi[3:]
    return np.array([[0.0, -w[2], w[1], v[0]],
                     [w[2], 0.0, -w[0], v[1]],
                     [-w[1], w[0], 0.0, v[2]],
                     [0.0, 0.0, 0.0, 0.0]])


def _project(T_cam: np.ndarray, P_world: np.ndarray) -> np.ndarray:
    """Normalised image coordinates (x, y) of a world point seen by a camera at T_cam."""
    Pc = T_cam[:3, :3].T @ (P_world - T_cam[:3, 3])
    return Pc[:2] / Pc[2]


def _random_rotation(rng) -> np.ndarray:
    return scipy.linalg.expm(_hat(np.r_[0, 0, 0, rng.normal(size=3)])[:3, :3])


# ---------------------------------------------------------------- interaction matrix
@pytest.mark.timeout(60)
def test_interaction_matrix_matches_projection_finite_differences():
    rng = np.random.default_rng(1)
    dt = 1e-6
    worst = 0.0
    for _ in range(200):
        T = np.eye(4)
        T[:3, :3] = _random_rotation(rng)
        T[:3, 3] = rng.normal(size=3)
        z = rng.uniform(0.03, 0.5)
        Pc = np.array([rng.uniform(-0.6, 0.6) * z, rng.uniform(-0.6, 0.6) * z, z])
        P = T[:3, :3] @ Pc + T[:3, 3]
        x, y = Pc[:2] / z
        L = interaction_matrix(x, y, z)
        assert L.shape == (2, 6)
        twists = [rng.normal(size=6)] + list(np.eye(6))  # random twist and each column alone
        for xi in twists:
            # Camera moved by exp of the twist (expressed in the camera frame), reprojected.
            f_plus = _project(T @ scipy.linalg.expm(_hat(xi) * dt), P)
            f_minus = _project(T @ scipy.linalg.expm(-_hat(xi) * dt), P)
            fd = (f_plus - f_minus) / (2 * dt)
            worst = max(worst, float(np.max(np.abs(L @ xi - fd))))
    assert worst < 1e-6, worst


def test_pixel_to_normalized_inverts_K():
    K = camera_K()
    rng = np.random.default_rng(2)
    xy = rng.uniform(-0.5, 0.5, size=(50, 2))
    uv = (K[:2, :2] @ xy.T).T + K[:2, 2]
    np.testing.assert_allclose(pixel_to_normalized(uv, K), xy, atol=1e-12)
    np.testing.assert_allclose(pixel_to_normalized(uv[3], K), xy[3], atol=1e-12)
    np.testing.assert_allclose(pixel_to_normalized([CAM["width"] / 2, CAM["height"] / 2], K), [0, 0])


# ---------------------------------------------------------------- kinematics Jacobians
def _random_qs(rng, k=10):
    return [Q_HOME] + [Q_HOME + rng.normal(0, 0.3, Q_HOME.size) for _ in range(k)]


@pytest.mark.timeout(60)
def test_camera_jacobian_matches_pose_finite_differences(kin):
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in _random_qs(rng):
        kin.update(q)
        J_cam = kin.J_cam.copy()
        T0 = pin.SE3(kin.T_cam)
        fd = np.zeros_like(J_cam)
        for j in range(q.size):
            e = np.zeros(q.size)
            e[j] = h
            kin.update(q + e)
            xi_p = pin.log6(T0.inverse() * pin.SE3(kin.T_cam)).vector
            kin.update(q - e)
            xi_m = pin.log6(T0.inverse() * pin.SE3(kin.T_cam)).vector
            fd[:, j] = (xi_p - xi_m) / (2 * h)  # [v; omega] in the camera frame at q
        np.testing.assert_allclose(J_cam, fd, atol=1e-7)


@pytest.mark.timeout(60)
def test_point_jacobians_and_rcm_jacobian_match_finite_differences(kin):
    rng = np.random.default_rng(4)
    h = 1e-6
    for q in _random_qs(rng):
        lam = rng.uniform(0.2, 0.9)
        kin.update(q)
        J_b, J_t = kin.J_base.copy(), kin.J_tip.copy()
        J_rcm = rcm_jacobian(kin.J_base, kin.J_tip, kin.p_base, kin.p_tip, lam)
        assert J_rcm.shape == (3, q.size + 1)

        def points(qq, ll):
            kin.update(qq)
            return kin.p_base.copy(), kin.p_tip.copy(), rcm_point(kin.p_base, kin.p_tip, ll)

        fd_b, fd_t, fd_r = (np.zeros((3, q.size)) for _ in range(3))
        for j in range(q.size):
            e = np.zeros(q.size)
            e[j] = h
            pp, pm = points(q + e, lam), points(q - e, lam)
            fd_b[:, j] = (pp[0] - pm[0]) / (2 * h)
            fd_t[:, j] = (pp[1] - pm[1]) / (2 * h)
            fd_r[:, j] = (pp[2] - pm[2]) / (2 * h)
        fd_lam = (points(q, lam + h)[2] - points(q, lam - h)[2]) / (2 * h)
        np.testing.assert_allclose(J_b, fd_b, atol=1e-7)
        np.testing.assert_allclose(J_t, fd_t, atol=1e-7)
        np.testing.assert_allclose(J_rcm[:, :-1], fd_r, atol=1e-7)
        np.testing.assert_allclose(J_rcm[:, -1], fd_lam, atol=1e-7)


def test_home_pose_geometry(kin):
    """The configured home pose passes the shaft through the trocar at lambda_initial."""
    kin.update(Q_HOME)
    assert kin.n_joints == 7
    np.testing.assert_allclose(np.linalg.norm(kin.p_tip - kin.p_base), ROBOT["scope_length"], atol=1e-9)
    assert np.linalg.norm(rcm_point(kin.p_base, kin.p_tip, LAM0) - TROCAR) < 1e-3
    assert kin.lower.shape == kin.upper.shape == kin.velocity.shape == (7,)
    assert np.all(kin.lower < kin.upper) and np.all(kin.velocity > 0)


def test_joint_name_order_is_respected():
    names = list(ROBOT["joint_names"])
    k1 = ScopeKinematics(ROOT / ROBOT["urdf_path"], names)
    k2 = ScopeKinematics(ROOT / ROBOT["urdf_path"], names[::-1])
    k1.update(Q_HOME)
    k2.update(Q_HOME[::-1])
    np.testing.assert_allclose(k1.T_cam, k2.T_cam, atol=1e-12)
    np.testing.assert_allclose(k1.J_cam, k2.J_cam[:, ::-1], atol=1e-12)
    np.testing.assert_allclose(k1.upper, k2.upper[::-1])


# ---------------------------------------------------------------- the law
def test_law_pixel_rows_map_joint_velocity_to_pixel_velocity(kin):
    """J_v (the law's first two rows) predicts the pixel motion of a point at (f_d, z_d)."""
    K = camera_K()
    rng = np.random.default_rng(5)
    law = IbvsRcmLaw()
    h = 1e-6
    for _ in range(10):
        q = Q_HOME + rng.normal(0, 0.1, 7)
        f_d = rng.uniform([100, 80], [540, 400])
        z_d = rng.uniform(0.04, 0.2)
        kin.update(q)
        out = law.compute(kin, K, f_d, f_d, z_d, LAM0, LAM0, TROCAR)
        ray = np.linalg.solve(K, np.r_[f_d, 1.0])
        P = kin.T_cam[:3, :3] @ (ray * z_d) + kin.T_cam[:3, 3]
        qd = rng.normal(size=7)

        def pix(qq):
            kin.update(qq)
            return (K[:2, :2] @ _project(kin.T_cam, P)) + K[:2, 2]

        fd = (pix(q + h * qd) - pix(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(out.J[:2, :7] @ qd, fd, rtol=1e-6, atol=1e-5)
        assert np.all(out.J[:2, 7] == 0)


def test_law_null_space_term_does_not_disturb_tasks(kin):
    K = camera_K()
    kin.update(Q_HOME)
    law = IbvsRcmLaw(IbvsRcmGains(k_f=(0.0, 0.0), k_rcm=(0.0, 0.0, 0.0), k_lambda=1.0))
    out = law.compute(kin, K, [300.0, 250.0], [320.0, 240.0], 0.08, 0.55, 0.45, TROCAR)
    x = np.r_[out.qdot, out.lam_dot]
    assert np.max(np.abs(out.J @ x)) < 1e-6 * np.max(np.abs(out.J)) * np.max(np.abs(x)) + 1e-12
    assert out.lam_dot < 0  # moving lambda toward lambda_d = 0.45


def test_law_at_rest_commands_zero(kin):
    K = camera_K()
    kin.update(Q_HOME)
    lam = float(np.dot(TROCAR - kin.p_base, kin.p_tip - kin.p_base) / np.sum((kin.p_tip - kin.p_base) ** 2))
    p_rcm = rcm_point(kin.p_base, kin.p_tip, lam)
    out = IbvsRcmLaw().compute(kin, K, [320.0, 240.0], [320.0, 240.0], 0.08, lam, lam, p_rcm)
    assert np.max(np.abs(out.qdot)) < 1e-12 and abs(out.lam_dot) < 1e-12


def test_damped_pinv_is_pinv_when_well_conditioned_and_bounded_when_singular():
    rng = np.random.default_rng(6)
    J = rng.normal(size=(5, 8))
    np.testing.assert_allclose(damped_pinv(J, 1e-12), np.linalg.pinv(J), atol=1e-9)
    # adaptive damping: exact pseudo-inverse above the threshold
    np.testing.assert_allclose(damped_pinv(J, 1e-4, 0.01), np.linalg.pinv(J), atol=1e-12)
    J[4] = J[3] * (1 + 1e-12)  # singular
    for thr in (0.0, 0.01):
        Jp = damped_pinv(J, 1e-4, thr)
        assert np.all(np.isfinite(Jp))
        assert np.linalg.norm(Jp, 2) <= 1.0 / (2 * np.sqrt(1e-4)) + 1e-9


class _FakeKin:
    """Kinematics stand-in whose camera cannot move the feature vertically (eps -> 0):
    the pixel rows of J lose rank, a true singularity of the augmented task."""

    def __init__(self, kin, eps, L):
        self.p_base, self.p_tip = kin.p_base.copy(), kin.p_tip.copy()
        self.J_base, self.J_tip = kin.J_base.copy(), kin.J_tip.copy()
        l2 = L[1] / np.linalg.norm(L[1])
        self.J_cam = kin.J_cam - (1.0 - eps) * np.outer(l2, l2 @ kin.J_cam)


def test_law_stays_bounded_near_a_singularity(kin):
    K = camera_K()
    kin.update(Q_HOME)
    f, f_d, z_d = np.array([200.0, 300.0]), np.array([320.0, 240.0]), 0.08
    L = interaction_matrix(*pixel_to_normalized(f_d, K), z_d)
    g = IbvsRcmGains()
    bound_pinv = max(1.0 / g.singular_threshold, 1.0 / (2.0 * np.sqrt(g.damping)))
    w = np.array([1 / K[0, 0], 1 / K[1, 1], 1, 1, 1])
    gains = np.r_[g.k_f, g.k_rcm]
    undamped = []
    for eps in (1.0, 0.1, 1e-2, 1e-3, 1e-4, 1e-6, 0.0):
        fake = _FakeKin(kin, eps, L)
        out = IbvsRcmLaw(g).compute(fake, K, f, f_d, z_d, LAM0, 0.5, TROCAR)
        x = np.r_[out.qdot, out.lam_dot]
        omega = g.k_lambda * (0.5 - LAM0)
        bound = (bound_pinv * np.linalg.norm(w * gains * out.e_t)
                 + abs(omega) * (1 + bound_pinv * np.linalg.norm(w * out.J[:, -1])))
        assert np.all(np.isfinite(x)) and np.linalg.norm(x) <= bound * (1 + 1e-9)
        raw = IbvsRcmLaw(IbvsRcmGains(damping=0.0)).compute(fake, K, f, f_d, z_d, LAM0, 0.5, TROCAR)
        undamped.append(np.linalg.norm(np.r_[raw.qdot, raw.lam_dot]))
    assert undamped[4] > 1e3 * undamped[0]  # the singularity is real: undamped, it blows up


def _closed_loop(kin, q0, lam0, lam_d, P_cam, seconds, dt=0.01):
    """Integrate q += dt qdot (kinematics only) with a fixed world target point."""
    K = camera_K()
    f_d = np.array([CAM["width"] / 2.0, CAM["height"] / 2.0])
    law = IbvsRcmLaw()
    q, lam = q0.copy(), lam0
    kin.update(q)
    P = kin.T_cam[:3, :3] @ P_cam + kin.T_cam[:3, 3]
    hist = []
    for _ in range(int(round(seconds / dt))):
        kin.update(q)
        Pc = kin.T_cam[:3, :3].T @ (P - kin.T_cam[:3, 3])
        f = K[:2, :2] @ (Pc[:2] / Pc[2]) + K[:2, 2]
        out = law.compute(kin, K, f, f_d, 0.08, lam, lam_d, TROCAR)
        rcm_err = np.linalg.norm(rcm_point(kin.p_base, kin.p_tip, lam) - TROCAR)
        hist.append((np.linalg.norm(f - f_d), rcm_err, lam))
        q = q + dt * out.qdot
        lam = lam + dt * out.lam_dot
    return np.array(hist)


@pytest.mark.timeout(120)
def test_closed_loop_centres_the_feature_and_keeps_the_rcm(kin):
    # Target 80 mm in front of the lens, off-centre by about (104, -78) px.
    h = _closed_loop(kin, Q_HOME, LAM0, 0.5, np.array([0.02, -0.015, 0.08]), seconds=10.0)
    px, rcm, lam = h[:, 0], h[:, 1], h[:, 2]
    assert px[0] > 100
    assert px[20] < 0.85 * px[0]           # sign: the feature moves toward f_d from the start (k_f 1.5)
    assert px[-1] < 1.0                     # converged below 1 px
    assert np.all(px[300:] < 5.0)
    assert np.max(rcm) < 1e-3               # RCM error stays below 1 mm throughout
    assert abs(lam[-1] - 0.5) < 0.01        # lambda regulated toward lambda_d


@pytest.mark.timeout(120)
def test_closed_loop_lambda_regulation_through_null_space(kin):
    """Feature already centred: only the null-space term acts; lambda -> lambda_d, image stays."""
    for lam_d in (LAM0 - 0.08, LAM0 + 0.08):
        h = _closed_loop(kin, Q_HOME, LAM0, lam_d, np.array([0.0, 0.0, 0.08]), seconds=15.0)
        px, rcm, lam = h[:, 0], h[:, 1], h[:, 2]
        err = np.abs(lam - lam_d)
        assert err[-1] < 0.1 * err[0]
        assert np.all(np.diff(err) <= 1e-9)  # monotone approach
        assert np.max(px) < 1.0
        assert np.max(rcm) < 1e-3


def test_law_returns_nan_not_an_exception_on_garbage_input(kin):
    kin.update(Q_HOME)
    out = IbvsRcmLaw().compute(kin, camera_K(), [np.nan, 240.0], [320.0, 240.0], 0.08, LAM0, LAM0, TROCAR)
    assert np.all(np.isnan(out.qdot)) and np.isnan(out.lam_dot)
