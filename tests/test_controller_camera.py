"""The camera model in force: the configured one until a valid CameraInfo, then its K; the
centring target is the principal point, not the image centre (issue 10)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.controller import MODE_TRACKING, ControllerParams, controller_from_params
from lapcam_nodes.core.params import ros_params

ROBOT = ros_params("config/robot.yaml")
Q0 = np.array(ROBOT["initial_joint_positions"])
CAM = CameraModel()                                   # the configured camera, 640x480, centred
OFF = dataclasses.replace(CAM, cx=CAM.cx + 40.0)      # a calibration 40 px right of centre


def core():
    c = controller_from_params(ControllerParams(), ROBOT, CAM)
    c.set_joint_state(0.0, ROBOT["joint_names"], Q0)
    return c


def test_configured_camera_until_a_valid_camera_info():
    c = core()
    assert c.notes == ["camera: configured camera model (config/camera.yaml)"]
    assert c.set_camera_info(0.0, CAM.K.ravel(), 640, 480) and c.camera_source.startswith("configured")
    # an uncalibrated driver's zeros: the K is refused with a reason, the frame still counts
    assert not c.set_camera_info(0.01, np.zeros(9), 640, 480)
    assert "no focal lengths" in c.rejections[-1] and c.image_received == 0.01
    assert c.camera_source.startswith("configured")
    # another size than the images': refused, and it is no fresh frame
    assert not c.set_camera_info(0.02, OFF.scaled(320, 240).K.ravel(), 320, 240)
    assert "320x240, but the images are 640x480" in c.rejections[-1] and c.image_received == 0.01
    # a valid one replaces the camera in force; the node logs the note
    c.notes.clear()
    assert c.set_camera_info(0.03, OFF.K.ravel(), 640, 480)
    assert c.camera_source.startswith("CameraInfo K") and "cx 360.00" in c.notes[-1]
    np.testing.assert_array_equal(c.principal_point, [360.0, 240.0])
    np.testing.assert_array_equal(c.K, OFF.K)


def test_baseline_centres_on_the_principal_point():
    c = core()
    c.set_camera_info(0.0, OFF.K.ravel(), 640, 480)
    c.set_tool(0.0, True, 420.0, 300.0, 0.9)
    out = c.step(0.0)
    assert out.mode == MODE_TRACKING and out.feature_desired == (360.0, 240.0)
    c.set_tool(0.01, True, 363.0, 242.0, 0.9)     # inside the deadband of the principal point: no lateral target
    c.set_joint_state(0.01, ROBOT["joint_names"], Q0)
    assert c.step(0.01).feature_desired == (363.0, 242.0)


@pytest.mark.timeout(300)
def test_closed_loop_settles_the_tip_at_an_off_centre_principal_point():
    """sim/closed_loop renders with a K whose principal point is 40 px right of the centre and
    sends it as CameraInfo; the controller (configured with the centred camera) switches to it
    and keeps the tool tip at the principal point, 40 px from the image centre."""
    from sim.closed_loop import configured_camera, run_closed_loop

    w, h = 320, 240
    cam = configured_camera(w, h)
    cam = dataclasses.replace(cam, cx=cam.cx + 40.0)
    r = run_closed_loop(8.0, w, h, "dwell", 0, camera=cam)
    assert r.extra["camera_in_force"].startswith("CameraInfo K") and "cx 200.00" in r.extra["camera_in_force"]
    late = r.t > 4.0
    uv = r.tip_uv[late & r.tip_in_view]
    to_pp = np.linalg.norm(uv - cam.principal_point, axis=1)
    to_centre = np.linalg.norm(uv - [w / 2, h / 2], axis=1)
    assert len(uv) > 50
    assert np.median(to_pp) < 12.0                 # at the principal point (deadband 8 px + tracker noise)
    assert np.median(to_centre) > 28.0             # not at the image centre
    assert r.rcm_error_mm.max() < 1.0 and r.qp_violation.max() < 1e-6
