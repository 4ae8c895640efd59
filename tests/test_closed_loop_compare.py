"""The closed-loop comparison (scripts/compare_closed_loop.py over sim/assistant_model.run_arm):
its arms run on the same held-out scenario through the product's controller, the human model
shakes the view more than the reactive baseline, the predictor arm reports what it predicted,
and ``--set`` reaches the arm's controller."""
import importlib.util
import json
import math
from pathlib import Path

import pytest

from sim.assistant_model import run_arm

ROOT = Path(__file__).resolve().parents[1]
MODEL = str(ROOT / "lapcam_nodes" / "models" / "direction_model.pt")


def _script():
    """scripts/compare_closed_loop.py as a module (scripts are run, not imported as packages)."""
    spec = importlib.util.spec_from_file_location("compare_closed_loop", ROOT / "scripts" / "compare_closed_loop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.timeout(300)
def test_compare_writes_the_table_for_each_arm(tmp_path):
    out = tmp_path / "cl.txt"
    assert _script().main(["--seeds", "100", "--duration", "4", "--arms", "reactive,human,full+reactive",
                     "--out", str(out), "--figure", str(tmp_path / "cl.png")]) == 0
    text = out.read_text()
    data = json.loads(out.with_suffix(".json").read_text())
    runs = {r["arm"]: r for r in data["runs"]}
    assert set(runs) == {"reactive", "human", "full+reactive"}
    for arm, r in runs.items():
        assert f"seed 100 {arm}" in text
        assert math.isfinite(r["e_cen_px"]) and math.isfinite(r["S_px"]) and r["frames"] > 50
        assert len(r["code"]) >= 12
    # the assistant's tremor and sway: more image shaking and pose jitter than the robot's baseline
    assert runs["human"]["S_px"] > runs["reactive"]["S_px"]
    assert runs["human"]["J_m_s"] > runs["reactive"]["J_m_s"]
    # the predictor arm says what it predicted: shares of zero directions and of strategies
    fr = runs["full+reactive"]
    assert 0.0 <= fr["predicted_zero_share"] <= 1.0
    assert abs(sum(fr["strategy_share"].values()) - 1.0) < 0.01
    assert "predicted zero" in text and (tmp_path / "cl.png").stat().st_size > 0


@pytest.mark.timeout(300)
def test_set_reaches_the_arms_controller():
    default = run_arm(100, "reactive", 4.0, MODEL)
    # a deadband wider than the view: the reactive baseline never re-centres, the camera stays put
    wide = run_arm(100, "reactive", 4.0, MODEL, overrides={"feature_deadband_px": 1000.0})
    assert wide["J_m_s"] < 0.5 * default["J_m_s"]
    with pytest.raises(ValueError):   # a name the controller does not have is refused, not ignored
        run_arm(100, "reactive", 1.0, MODEL, overrides={"no_such_parameter": 1.0})


def test_setting_parses_json_values_and_refuses_bad_text():
    ccl = _script()
    assert ccl._setting("hold=28") == ("hold", 28)
    assert ccl._setting('names=["a", "b"]') == ("names", ["a", "b"])
    assert ccl._setting("mode=baseline") == ("mode", "baseline")
    with pytest.raises(SystemExit):
        ccl._setting("no equals sign")
