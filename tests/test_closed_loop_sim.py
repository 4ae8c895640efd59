"""The whole loop in one process on the pybullet world (no DDS): the reactive baseline
keeps the instrument tip in view, the RCM holds and the filter never reports a violation."""
import numpy as np
import pytest

from lapcam_nodes.core.controller import MODE_TRACKING
from sim.closed_loop import run_closed_loop


@pytest.mark.timeout(240)
def test_baseline_follows_the_sweep():
    r = run_closed_loop(20.0, 320, 240, "sweep")
    centre = np.array([160.0, 120.0])
    assert r.tip_in_view.mean() >= 0.95
    assert r.rcm_error_mm.max() < 1.0
    assert np.max(r.qp_violation) <= 1e-6
    assert np.mean(r.modes == MODE_TRACKING) > 0.9
    # It follows: the true tip stays near the centre on average (the sweep spans the view).
    err = np.linalg.norm(r.tip_uv[r.tip_in_view] - centre, axis=1)
    assert np.median(err) < 25.0
    # and the camera really moved (a still camera would not be following anything)
    assert np.ptp(r.camera_xyz, axis=0).max() > 0.005
