"""The ROS-free cores number their states as the messages do: one meaning per number on the wire."""
from __future__ import annotations

from lapcam_msgs.msg import CleaningState, ControllerStatus, DirectionCommand, ViewQuality

from lapcam_nodes.core import cleaning, controller, view_quality


def test_cleaning_states_match_the_message():
    on_wire = {k: getattr(CleaningState, k) for k in dir(CleaningState)
               if k.isupper() and isinstance(getattr(CleaningState, k), int)}
    assert on_wire == {name: value for value, name in cleaning.STATE_NAMES.items()}


def test_view_quality_levels_match_the_message():
    for value, name in view_quality.LEVEL_NAMES.items():
        assert getattr(ViewQuality, f"LEVEL_{name.upper()}") == value


def test_controller_modes_match_the_message():
    for name in ("MODE_HOLD", "MODE_TRACKING", "MODE_ESTOP", "MODE_CLEANING", "MODE_FAULT"):
        assert getattr(controller, name) == getattr(ControllerStatus, name)


def test_direction_sources_are_the_message_strings():
    assert controller.VOICE == DirectionCommand.SOURCE_VOICE
    assert controller.PREDICTOR == DirectionCommand.SOURCE_PREDICTOR
