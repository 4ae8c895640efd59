"""One default per setting: the settings dataclasses, the ROS parameters and config/ agree.

Each core's settings dataclass holds the only default. Shown three ways: the empty parameter
set builds the defaults; every value a config/ file sets is either the default or carries an
"on purpose:" comment saying why it differs; and each node, started in this process with an
empty parameter set, with its config/ files, or with ``-p`` overrides, runs its core with
exactly those settings and declares every name its config files use.
"""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from lapcam_nodes.core.asr import AsrParams, EndpointerParams
from lapcam_nodes.core.camera import CameraModel
from lapcam_nodes.core.cleaning import CleaningParams
from lapcam_nodes.core.controller import ControllerParams, controller_param_defaults
from lapcam_nodes.core.instruments import InstrumentParams
from lapcam_nodes.core.params import flat_defaults, from_flat, ros_params
from lapcam_nodes.core.tool_tracker import TrackerParams
from lapcam_nodes.core.view_quality import ViewQualityParams
from lapcam_nodes.core.voice_commands import VoiceParams
from lapcam_nodes.description import RobotConfig

CONFIG = Path(__file__).resolve().parents[1] / "config"

#: every core's settings, its ROS parameter prefix and the config/ file that sets them
SETTINGS = [
    (RobotConfig, "", "robot.yaml"),
    (CameraModel, "", "camera.yaml"),
    (TrackerParams, "tracker.", "tracker.yaml"),
    (InstrumentParams, "instruments.", "tracker.yaml"),
    (CleaningParams, "", "supervisor.yaml"),
    (ViewQualityParams, "view_quality.", "supervisor.yaml"),
    (VoiceParams, "", "speech.yaml"),
    (AsrParams, "asr.", "speech.yaml"),
    (EndpointerParams, "endpointer.", "speech.yaml"),
]


@pytest.mark.parametrize("cls, prefix, _file", SETTINGS, ids=[s[0].__name__ for s in SETTINGS])
def test_the_empty_parameter_set_builds_the_defaults(cls, prefix, _file):
    assert from_flat(cls, {}, prefix) == cls()
    flat = flat_defaults(cls, prefix)
    assert flat and all(k.startswith(prefix) for k in flat)
    assert from_flat(cls, flat, prefix) == cls()          # the flat form round-trips
    with pytest.raises(ValueError, match="unknown"):
        from_flat(cls, {prefix + "no_such_setting": 1}, prefix)


def _comments(path: Path) -> dict[str, str]:
    """Dotted key -> the comment on its line (and on the indented lines right after it)."""
    out, stack, last = {}, [], None
    for line in path.read_text().splitlines():
        m = re.match(r"^(\s*)([A-Za-z_][\w]*)\s*:(.*)$", line)
        if m and not line.lstrip().startswith("#"):
            indent, key, rest = len(m.group(1)), m.group(2), m.group(3)
            stack = [(i, k) for i, k in stack if i < indent]
            stack.append((indent, key))
            last = ".".join(k for _, k in stack if k not in ("/**", "ros__parameters"))
            out[last] = rest.split("#", 1)[1] if "#" in rest else ""
        elif last and line.lstrip().startswith("#") and len(line) - len(line.lstrip()) > 8:
            out[last] += " " + line.lstrip("# ")
    return out


@pytest.mark.parametrize("name", sorted({s[2] for s in SETTINGS}))
def test_config_files_set_the_defaults_or_say_why_not(name):
    path = CONFIG / name
    flat = ros_params(path)
    comments = _comments(path)
    mine = [(cls, prefix) for cls, prefix, f in SETTINGS if f == name]
    for cls, prefix in mine:
        from_flat(cls, flat, prefix, strict=bool(prefix))   # no typo'd names in a section (the node
                                                            # test below checks top-level names)
        defaults = flat_defaults(cls, prefix)
        for key, value in flat.items():
            if key in defaults and from_flat(cls, {key: value}, prefix) != cls():
                assert "on purpose:" in comments.get(key, ""), (
                    f"config/{name}: {key} = {value!r} differs from the {cls.__name__} default "
                    f"{defaults[key]!r} without an 'on purpose:' comment")


# ---------------------------------------------------------------- nodes, in this process
def _node(factory, argv: list[str]):
    import rclpy

    rclpy.init(args=["node", "--ros-args", *argv])
    try:
        node = factory()
    except BaseException:
        rclpy.shutdown()
        raise
    return node


def _close(node):
    import rclpy

    if hasattr(node, "close"):
        node.close()
    node.destroy_node()
    rclpy.shutdown()


def _tracker(node):
    return {TrackerParams: node.tracker.params}


def _supervisor(node):
    return {CleaningParams: dataclasses.replace(node.core.sup.p, scope_length_m=CleaningParams().scope_length_m),
            ViewQualityParams: node.core.monitor.p}


def _voice(node):
    return {VoiceParams: node.params}


def _audio(node):
    return {AsrParams: node.recognizer.params, EndpointerParams: node.endpointer.p}


def _camera(node):
    return {CameraModel: node.camera}


def _plain(x):
    """A settings tree as plain, comparable values (the controller's limits hold arrays)."""
    import numpy as np

    if dataclasses.is_dataclass(x):
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (np.ndarray, tuple, list)):
        return [_plain(v) for v in x]
    if isinstance(x, float) and x != x:
        return "nan"                     # NaN settings (unset targets) compare equal
    return x


def _controller(node):
    return {ControllerParams: _plain(node.core.p)}


#: the controller in this process: no memory locking (it would lock pytest's) and no cycle thread
CONTROLLER_HERE = ["-p", "loop.lock_memory:=false", "-p", "loop.own_thread:=false"]


NODES = {
    "tool_tracker": ("lapcam_nodes.tool_tracker_node:ToolTrackerNode", _tracker, ["tracker.yaml"],
                     ["-p", "tracker.open_px:=4", "-p", "tracker.rel_threshold:=0.3"]),
    "lens_cleaning_supervisor": ("lapcam_nodes.lens_cleaning_supervisor:LensCleaningSupervisor", _supervisor,
                                 ["robot.yaml", "supervisor.yaml"],
                                 ["-p", "view_quality.tau_cont:=0.2", "-p", "max_attempts:=3"]),
    "speech_override": ("lapcam_nodes.speech_override:SpeechOverride", _voice, ["speech.yaml"],
                        ["-p", "max_len:=40"]),
    # speech.yaml is speech_override's file; the audio node's asr.* / endpointer.* live beside it
    "speech_audio": ("lapcam_nodes.speech_audio:SpeechAudio", _audio, [],
                     ["-p", "asr.min_confidence:=0.6", "-p", "endpointer.end_silence_s:=0.4"]),
    "camera_stream": ("lapcam_nodes.camera_stream:CameraStream", _camera, ["camera.yaml"],
                      ["-p", "cx:=360.0", "-p", "fx:=500.0", "-p", "fy:=500.0"]),
    "ibvs_rcm_controller": ("lapcam_nodes.ibvs_rcm_controller:IbvsRcmControllerNode", _controller,
                            ["robot.yaml", "camera.yaml", "controller.yaml"],
                            ["-p", "k_f:=[1.0, 1.2]", "-p", "limits.v_tip_max:=0.01", "-p", "tool_timeout:=0.2"]),
}


def _factory(spec: str):
    import importlib

    module, name = spec.split(":")
    return getattr(importlib.import_module(module), name)


def _expected(cores, flat: dict):
    prefixes = {cls: prefix for cls, prefix, _ in SETTINGS}
    return {cls: (_plain(ControllerParams.from_flat({k: v for k, v in flat.items() if k in controller_param_defaults()},
                                                    joint_names=RobotConfig().joint_names))
                  if cls is ControllerParams else from_flat(cls, flat, prefixes[cls], strict=False))
            for cls in cores}


def _overrides(argv: list[str]) -> dict:
    import yaml

    out = {}
    for a in argv:
        if a != "-p" and not a.startswith("loop."):
            k, v = a.split(":=")
            out[k] = yaml.safe_load(v)
    return out


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", sorted(NODES))
def test_nodes_run_their_cores_with_the_parameters_given(name):
    spec, settings, files, overrides = NODES[name]
    factory = _factory(spec)
    paths = [CONFIG / f for f in files]
    cases = [([], {}),
             ([a for p in paths for a in ("--params-file", str(p))], ros_params(*paths)),
             (overrides, _overrides(overrides))]
    here = CONTROLLER_HERE if name == "ibvs_rcm_controller" else []
    for argv, flat in cases:
        node = _node(factory, argv + here)
        try:
            got = settings(node)
            assert got == _expected(got, flat), f"{name} with {argv}"
            if flat and argv[0] == "--params-file":
                undeclared = sorted(k for k in flat if not node.has_parameter(k))
                assert not undeclared, f"{name}: config/{files} set parameters the node never declares: {undeclared}"
        finally:
            _close(node)
    assert got != _expected(got, {}), "the -p overrides did not reach the core"
