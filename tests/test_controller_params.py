"""One default per controller setting, one builder: the dataclasses hold the shipped values,
config/controller.yaml equals them, and every way of building the core gets the same one."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.controller import (ControllerParams, controller_from_params,
                                          controller_param_defaults)
from lapcam_nodes.core.ibvs import IbvsRcmGains
from lapcam_nodes.core.params import flat_defaults, ros_params
from lapcam_nodes.core.realtime import LoopSettings
from lapcam_nodes.core.safety_filter import urdf_joint_limits

pytestmark = pytest.mark.timeout(120)
ROBOT = ros_params("config/robot.yaml")


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_config_file_is_the_defaults():
    cfg = ros_params("config/controller.yaml")
    defaults = {**controller_param_defaults(), **flat_defaults(LoopSettings, "loop.")}
    diff = {k: (v, cfg.get(k, "missing")) for k, v in defaults.items() if not _same(v, cfg.get(k, "missing"))}
    assert not diff
    from lapcam_nodes.ibvs_rcm_controller import NODE_PARAMS   # the node's own keys
    assert all(_same(cfg[k], NODE_PARAMS[k]) for k in set(cfg) - set(defaults))


def test_shipped_gains_are_the_dataclass_defaults():
    g = IbvsRcmGains()
    assert (g.k_f, g.k_lambda, g.lambda_weight) == ((1.5, 1.5), 3.0, 10.0)
    p = ControllerParams()
    assert p.gains == g and p.limits.k_rcm == g.k_rcm


def test_stop_time_cap_applies_however_the_params_are_built():
    _, _, vel = urdf_joint_limits()
    cap = np.minimum(0.5 * vel, 2.0 * 0.08)
    direct = ControllerParams()
    from_file = ControllerParams.from_flat(ros_params("config/controller.yaml"), ROBOT["urdf_path"],
                                           ROBOT["joint_names"])
    for p in (direct, from_file):
        np.testing.assert_allclose(p.limits.qdot_max, cap)
    off = ControllerParams.from_flat({"limits.stop_time_s": 0.0})
    np.testing.assert_allclose(off.limits.qdot_max, 0.5 * vel)


def test_from_flat_round_trip_and_typos():
    flat = controller_param_defaults()
    p = ControllerParams.from_flat(flat, ROBOT["urdf_path"], ROBOT["joint_names"])
    ref = ControllerParams()
    assert p.gains == ref.gains and p.rate_hz == ref.rate_hz and p.limits.planes[0][1] == pytest.approx(0.07)
    changed = ControllerParams.from_flat({"k_f": [2.0, 2.5], "limits.workspace": [0, 0, -1, 0.05, 1, 0, 0, 0.9],
                                          "mode": "predictor"})
    assert changed.gains.k_f == (2.0, 2.5) and len(changed.limits.planes) == 2 and changed.mode == "predictor"
    with pytest.raises(ValueError, match="limits.v_tip"):
        ControllerParams.from_flat({"limits.v_tip": 0.1})
    with pytest.raises(ValueError, match="k_lamda"):
        ControllerParams.from_flat({"k_lamda": 1.0}, strict=True)
    with pytest.raises(ValueError, match="mode"):
        ControllerParams.from_flat({"mode": "auto"})


def test_one_builder_for_node_loop_and_expert():
    """The node, sim/closed_loop and sim/expert build the core through controller_from_params."""
    from sim.expert import expert_controller

    cam = CameraModel(320, 240)
    a = controller_from_params(ros_params("config/controller.yaml"), ROBOT, cam)
    b = controller_from_params(ControllerParams(), ROBOT, cam)
    e = expert_controller(cam, ROBOT, s_u=30.0)
    for c in (a, b, e):
        assert c.p.gains.k_lambda == 3.0 and c.filter.limits.qdot_max.max() == pytest.approx(0.16)
    assert e.p.mode == "predictor" and e.p.s_u == 30.0
    src = open("lapcam_nodes/ibvs_rcm_controller.py").read() + open("sim/closed_loop.py").read()
    assert src.count("controller_from_params(") == 2 and "ControllerCore(" not in src
