"""Bag (or video) -> signals -> events.

``parse_bag(path)`` reads only what a real recording holds: the camera images
(``/camera/image_raw``, any sensor_msgs/msg/Image topic if that one is missing) and,
optionally, ``/joint_states`` (kept as kinematic context in the signals).  It never
reads a ``truth.json`` sidecar.  Frame times are the image header stamps (the log
time when a stamp is zero), reported relative to the first frame (``t0`` is kept).

``detect_events(signals, params)`` runs the four detectors and builds x_k for each
event (representation.py).  Detection is cheap; signal extraction is what costs,
so ``ParseResult.signals`` can be saved (``.npz``) and re-detected with other
parameters (the tuning does that).
"""
from __future__ import annotations

import json
import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from lapcam_nodes.bag import BagReader
from lapcam_nodes.bag.schema import BagCorruptError, BagError
from lapcam_nodes.core.instruments import IDS

from .contamination import contamination_mask, detect_contamination, detect_withdrawals, link_withdrawals
from .depth import METRIC_DEPTH_SOURCES, axial_travel_of, depth_signal, detect_depth
from lapcam_nodes.bag.cdr_read import FAST_READERS, same_fields
from .interaction import detect_interaction
from .kinematic_depth import camera_motion
from .params import EventParams
from .representation import FEATURE_NAMES, Event, event_features
from .signals import SignalExtractor, Signals, savgol
from .visibility import close_view, detect_visibility, parallax_held, rolling_reference, visibility_series

__all__ = ["EventParseError", "ParseResult", "parse_bag", "parse_video", "detect_events",
           "find_bags", "iter_bag_frames", "result_to_json", "write_result", "load_events"]

FORMAT = "lapcam-events/1"


class EventParseError(RuntimeError):
    """A bag that cannot be parsed (missing, truncated, no image topic, bad frames)."""


@dataclass
class ParseResult:
    source: str
    events: list[Event]
    signals: Signals
    params: EventParams
    info: dict[str, Any] = field(default_factory=dict)


def find_bags(directory: str | Path) -> list[Path]:
    """Bag folders (with a metadata.yaml or an .mcap) directly under ``directory``."""
    d = Path(directory)
    if not d.is_dir():
        raise EventParseError(f"{d}: not a directory")
    out = []
    for c in sorted(d.iterdir()):
        if c.is_dir() and (any(c.glob("*.mcap")) or (c / "metadata.yaml").is_file()):
            out.append(c)
        elif c.is_file() and c.suffix == ".mcap":
            out.append(c)
    return out


def _image_topic(reader: BagReader, wanted: str) -> str:
    topics = reader.topics()
    if wanted in topics:
        return wanted
    imgs = [t for t, ty in topics.items() if ty == "sensor_msgs/msg/Image"]
    if not imgs:
        raise EventParseError(f"{reader.path}: no sensor_msgs/msg/Image topic (topics: {sorted(topics)})")
    return sorted(imgs)[0]


def iter_bag_frames(path: str | Path, params: EventParams | None = None, allow_truncated: bool = False,
                    joints: list | None = None, on_joints=None, on_info=None
                    ) -> Iterator[tuple[float, np.ndarray]]:
    """(t, rgb) per image message, in file (time) order.

    Joint states are appended to ``joints`` as (t, q) and/or passed to
    ``on_joints(t, q, names)`` as they come; the first camera info's K goes to
    ``on_info(K)``.
    """
    from lapcam_nodes.image_codec import image_to_rgb

    p = params or EventParams()
    try:
        reader = BagReader(path)
    except BagError as exc:
        raise EventParseError(f"cannot open bag {path}: {exc}") from exc
    rep = reader.check()
    if rep.truncated or rep.corrupt_chunks:
        msg = (f"bag {path} is truncated or damaged ({'; '.join(rep.problems) or 'no footer'}; "
               f"{rep.messages} complete messages). Recover it first "
               f"(python -m lapcam_nodes.bag.cli recover) or parse the readable part with --allow-truncated")
        if not allow_truncated:
            raise EventParseError(msg)
    img_topic = _image_topic(reader, p.signals.image_topic)
    topics = [img_topic]
    all_topics = reader.topics()
    if p.signals.joint_topic in all_topics:
        topics.append(p.signals.joint_topic)
    info_topic = img_topic.rsplit("/", 1)[0] + "/camera_info"
    if on_info is not None and all_topics.get(info_topic) == "sensor_msgs/msg/CameraInfo":
        topics.append(info_topic)
    have_info = False
    last_t = -math.inf
    fast: dict[int, Any] = {}     # channel id -> cdr_read reader, or None (generic decoder)

    def generic(m):
        try:
            dec = reader.decoder_for(m.channel)
        except BagError as exc:
            raise BagError(f"{reader.path}: {exc}") from None
        try:
            return dec(m.data)
        except Exception as exc:  # rclpy RMWError, the dynamic decoder's struct/Unicode errors
            why = (str(exc).splitlines() or [""])[0][:200] or type(exc).__name__
            raise BagCorruptError(
                f"{reader.path}: message at log time {m.log_time_ns} on {m.topic} does not "
                f"decode as {m.type or '?'} ({why})") from None

    def decode(m):
        # images and joint states: read directly (lapcam_nodes.bag.cdr_read), checked against the generic
        # decoder on the channel's first message; anything else, or a payload the
        # direct reader refuses, goes through the bag reader's decoder
        cid = m.channel.id
        rd = fast.get(cid, False)
        if rd is False:
            rd = FAST_READERS.get(m.type) if m.channel.message_encoding == "cdr" else None
            msg = generic(m)
            if rd is not None:
                try:
                    ok = same_fields(rd(m.data), msg)
                except (ValueError, struct.error):
                    ok = False
                rd = rd if ok else None
            fast[cid] = rd
            return msg
        if rd is not None:
            try:
                return rd(m.data)
            except (ValueError, struct.error, UnicodeDecodeError):
                pass
        return generic(m)

    for m in reader.raw_messages(topics, tolerate_truncation=allow_truncated):
        topic = m.topic
        if topic == info_topic and (have_info or on_info is None):
            continue                    # only the first camera info is used: not decoded
        msg = decode(m)
        st = getattr(msg, "header", None)
        stamp = None
        if st is not None:
            ns = int(st.stamp.sec) * 1_000_000_000 + int(st.stamp.nanosec)
            stamp = ns * 1e-9 if ns > 0 else None
        t = stamp if stamp is not None else m.log_time_ns * 1e-9
        if topic == img_topic:
            if t <= last_t:
                continue   # duplicate or out-of-order frame: keep time strictly increasing
            last_t = t
            try:
                rgb = image_to_rgb(msg)
            except ValueError as exc:
                raise EventParseError(f"{path}: bad image at t={t:.3f}: {exc}") from exc
            yield t, rgb
        elif topic == info_topic:
            if len(msg.k) == 9 and float(msg.k[0]) > 0:
                on_info(list(msg.k))
                have_info = True
        else:
            q = list(msg.position)
            if joints is not None:
                joints.append((t, q))
            if on_joints is not None and q:
                on_joints(t, q, list(msg.name))


def detect_events(sig: Signals, params: EventParams | None = None) -> list[Event]:
    """All events of one recording, with x_k and masks, sorted by start time."""
    p = params or EventParams()
    vqp = p.signals.view_quality
    t = sig.t
    cont_raw = detect_contamination(t, sig.s_cont, vqp, p.contamination)
    withdrawals = detect_withdrawals(t, sig.brightness, p.contamination) if sig.brightness.size == t.size else []
    cont_mask = contamination_mask(sig.s_cont, vqp, p.contamination)
    out_mask = np.zeros(t.size, bool)            # scope out for cleaning, with its fades
    for a, b in withdrawals:
        out_mask |= (t >= a - p.contamination.fade_margin_s) & (t <= b + p.contamination.fade_margin_s)
    sat_rel = None
    if sig.saturation.size == t.size:
        s_ref = rolling_reference(t, sig.saturation, p.visibility.ref_window_s, p.visibility.ref_percentile,
                                  ~cont_mask & ~out_mask)
        with np.errstate(divide="ignore", invalid="ignore"):
            sat_rel = np.where(s_ref > 0, sig.saturation / s_ref, np.nan)
    cont = link_withdrawals(cont_raw, withdrawals, p.contamination, t, sig.dlogz_dt, sat_rel)
    # offline references exclude contaminated frames and the withdrawn scope
    use = ~cont_mask & ~out_mask
    seg = np.cumsum(np.asarray(sig.cut, int))     # scene id: references never span a hard cut
    f_ref = rolling_reference(t, sig.focus, p.visibility.ref_window_s, p.visibility.ref_percentile, use,
                              segment=seg)
    c_ref = rolling_reference(t, sig.contrast, p.visibility.ref_window_s, p.visibility.ref_percentile, use,
                              segment=seg)
    with np.errstate(divide="ignore", invalid="ignore"):
        f_rel = np.where(f_ref > 0, sig.focus / f_ref, np.nan)
        c_rel = np.where(c_ref > 0, sig.contrast / c_ref, np.nan)
    v = visibility_series(t, sig.focus, sig.contrast, p.visibility, use,
                          sig.saturation if sig.saturation.size == t.size else None, seg)
    excl = out_mask.copy()                       # a dark, withdrawn scope is not smoke
    settle = p.visibility.after_cleaning_s       # nor the re-inserted scope's view settling
    for _, b in withdrawals:
        excl |= (t > b) & (t <= b + p.contamination.fade_margin_s + settle + 1e-9)
    if p.visibility.exclude_contaminated and cont:
        for a, b, _ in cont:
            excl |= (t >= a - 1e-9) & (t <= b + settle + 1e-9)
    # (across "cuts" too: the metric parallax needs joint states, so these are one continuous
    # recording, whose cuts are the light's jumps on a close approach, not edits)
    close = fit = None
    if sig.par_rho.size == t.size:
        close = close_view(t, sig.par_rho, p.visibility.ref_window_s, p.visibility.close_rel, use)
        fit = parallax_held(sig.par_rho)
    vis = detect_visibility(t, v, p.visibility, excl, close, fit)
    seen = sig.tip_visible | (sig.n_tips > 0) if sig.n_tips.size == t.size else sig.tip_visible
    nonrigid = savgol(1.0 - np.where(sig.motion_ok, sig.inlier_frac, 0.0),
                      max(3, int(round(p.signals.sg_window_s * sig.fps))), p.signals.sg_order)
    # which identified instrument the tracked tool is, per frame
    tracked = (sig.tip_visible[:, None] & sig.inst_visible
               & (np.hypot(sig.inst_u - sig.tip_u[:, None], sig.inst_v - sig.tip_v[:, None])
                  <= p.signals.tip_merge_px)) if sig.has_instruments else None
    if p.interaction.detector == "learned" and tracked is not None:
        inter = _learned_interactions(sig, p.interaction.model_path, tracked)
    elif p.interaction.per_instrument and tracked is not None:
        # the view-wide non-rigidity belongs to the tool the camera follows (a press close to the
        # scope), so it enters the score of the instrument that is the tracked tool on that frame
        inter = [(a, b, sub, k) for k in range(len(IDS))
                 for a, b, sub in detect_interaction(t, sig.inst_sdef[:, k], sig.inst_speed[:, k],
                                                     sig.inst_visible[:, k], p.interaction,
                                                     nonrigid * tracked[:, k])]
    else:
        inter = [(a, b, sub, None) for a, b, sub in detect_interaction(t, sig.sdef, sig.tip_speed, seen,
                                                                        p.interaction, nonrigid)]
    logz, depth_src, _z0 = depth_signal(sig, p.depth, p.signals.urdf_path, p.signals.depth_cutoff_hz,
                                        p.signals.depth_filter_order)
    dep = detect_depth(t, logz, p.depth, axial_travel_of(sig, p.signals.urdf_path)
                       if depth_src in METRIC_DEPTH_SOURCES else None)
    cut_t = t[np.asarray(sig.cut, bool)]
    t_min = {"interaction": p.interaction.t_min_s, "depth": p.depth.t_min_s,
             "visibility": p.visibility.t_min_s, "contamination": p.contamination.t_min_s}
    events: list[Event] = []
    for etype, found in (("interaction", inter), ("depth", [(*e, None) for e in dep]),
                         ("visibility", [(*e, None) for e in vis]), ("contamination", [(*e, None) for e in cont])):
        for a, b, sub, k in _split_at_cuts(found, t, cut_t, t_min[etype]):
            x, m = event_features(sig, etype, a, b, f_rel, c_rel, v, logz, instrument=k)
            ident = IDS[k] if k is not None else ""
            if etype == "interaction" and k is None and tracked is not None:
                ident = _identity(t, tracked, a, b)
            cam = _camera_motion(sig, a, b, p.signals.urdf_path)
            pan, axial = (cam[:2], cam[2]) if cam is not None else (None, None)
            events.append(Event(etype, sub, float(a), float(b), x, m, ident, pan, axial))
    events.sort(key=lambda e: (e.t_s, e.type, e.instrument))
    return events


def _learned_interactions(sig: Signals, model_path: str, tracked: np.ndarray) -> list[tuple[float, float, str, Any]]:
    """The learned detector's events as (t_s, t_e, subtype, instrument index or None): a primary
    tool's action is the tracked tool's (None: its features and identity as in the rules path); a
    secondary one is the other identified instrument's, when it is seen over the interval."""
    from .learned_interaction import load_detector

    t = sig.t
    out = []
    for a, b, role in load_detector(model_path).predict(sig):
        k = None
        if role == "secondary":
            sel = (t >= a - 1e-9) & (t <= b + 1e-9)
            primary = int(np.argmax(tracked[sel].mean(axis=0))) if sel.any() else 0
            other = 1 - primary
            if sel.any() and sig.inst_visible[sel, other].mean() >= 0.5:
                k = other
        out.append((a, b, "manipulation", k))
    return out


def _camera_motion(sig: Signals, a: float, b: float, urdf_path: str) -> tuple[float, float, float] | None:
    """The camera's pan and axial travel over [a, b] from the bag's joint states (None without
    them, or for joints that do not fit the URDF)."""
    if not sig.joint_q.size:
        return None
    try:
        return camera_motion(sig.joint_t, sig.joint_q, a, b, urdf_path or None, sig.joint_names or None)
    except (ValueError, OSError, RuntimeError):
        return None


def _identity(t: np.ndarray, tracked: np.ndarray, a: float, b: float) -> str:
    """The identity of the instrument that was the tracked tool over most of [a, b] ("" if none)."""
    sel = (t >= a - 1e-9) & (t <= b + 1e-9)
    share = tracked[sel].mean(axis=0) if sel.any() else np.zeros(len(IDS))
    k = int(np.argmax(share))
    return IDS[k] if share[k] >= 0.5 else ""


def _split_at_cuts(found: list[tuple[float, float, str, Any]], t: np.ndarray, cut_t: np.ndarray,
                   t_min: float) -> list[tuple[float, float, str, Any]]:
    """An event never spans a hard cut (a new scene): split there, drop pieces < T_min."""
    if cut_t.size == 0:
        return found
    out = []
    for a, b, sub, k in found:
        inside = cut_t[(cut_t > a + 1e-9) & (cut_t <= b + 1e-9)]
        edges = [a]
        for c in inside:
            i = int(np.searchsorted(t, c))          # the cut frame starts the new scene
            edges += [float(t[i - 1]), float(c)]
        edges.append(b)
        for s_, e_ in zip(edges[0::2], edges[1::2]):
            if e_ - s_ >= t_min - 1e-9:
                out.append((s_, e_, sub, k))
    return out


def _finish(source: str, ex: SignalExtractor, params: EventParams, t_wall: float,
            extra: dict[str, Any]) -> ParseResult:
    try:
        sig = ex.finish()
    except ValueError as exc:
        raise EventParseError(f"{source}: {exc}") from exc
    events = detect_events(sig, params)
    wall = time.perf_counter() - t_wall
    info = {"frames": sig.n, "duration_s": sig.duration, "fps": sig.fps, "t0": sig.t0,
            "input_size": list(sig.input_size), "work_size": list(sig.work_size),
            "wall_s": wall, "video_s_per_wall_s": (sig.duration + (1.0 / sig.fps if sig.n > 1 else 0.0)) / wall
            if wall > 0 else float("nan")}
    info.update(extra)
    return ParseResult(source, events, sig, params, info)


def parse_bag(path: str | Path, params: EventParams | None = None, allow_truncated: bool = False
              ) -> ParseResult:
    """Parse one bag folder (or bare .mcap). Raises EventParseError with a clear message."""
    p = params or EventParams()
    t_wall = time.perf_counter()
    ex = SignalExtractor(p.signals)
    n = 0
    try:
        for t, rgb in iter_bag_frames(path, p, allow_truncated, on_joints=ex.add_joint_state,
                                      on_info=ex.set_camera_info):
            ex.update(t, rgb)
            n += 1
    except BagError as exc:
        raise EventParseError(f"{path}: {exc}") from exc
    if n < 2:
        raise EventParseError(f"{path}: {n} image(s); need at least 2 frames")
    truncated = False
    try:
        truncated = BagReader(path).check().truncated
    except BagError:
        pass
    return _finish(str(path), ex, p, t_wall, {"truncated": bool(truncated),
                                              "parallax_depth": ex.parallax_off or "on"})


def parse_video(path: str | Path, params: EventParams | None = None, fps: float | None = None,
                max_frames: int | None = None, start_frame: int = 0) -> ParseResult:
    """Parse a video file (frames at i / fps; fps from the file unless given)."""
    import cv2

    p = params or EventParams()
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise EventParseError(f"cannot open video {path}")
    rate = float(fps or cap.get(cv2.CAP_PROP_FPS) or 30.0)
    t_wall = time.perf_counter()
    ex = SignalExtractor(p.signals)
    i = 0
    used = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        if i >= start_frame:
            ex.update(i / rate, np.ascontiguousarray(bgr[:, :, ::-1]))
            used += 1
            if max_frames is not None and used >= max_frames:
                break
        i += 1
    cap.release()
    if used < 2:
        raise EventParseError(f"{path}: {used} frame(s) read")
    return _finish(str(path), ex, p, t_wall, {"start_frame": start_frame})


def result_to_json(res: ParseResult) -> dict[str, Any]:
    return {"format": FORMAT, "source": res.source, "info": res.info,
            "feature_names": list(FEATURE_NAMES),
            "events": [e.to_json() for e in res.events],
            "params": res.params.to_dict()}


def write_result(res: ParseResult, out_json: str | Path, signals_npz: str | Path | None = None) -> None:
    out_json = Path(out_json)
    out_json.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_json.with_suffix(out_json.suffix + ".tmp")
    tmp.write_text(json.dumps(result_to_json(res), indent=1))
    tmp.replace(out_json)
    if signals_npz is not None:
        res.signals.save(signals_npz)


def redetect_file(events_json: str | Path, signals_npz: str | Path, params: EventParams | None = None) -> ParseResult:
    """Detect the events again from saved signals (new parameters or a new detector, no video
    decoding) and rewrite the events file in place; its info (frames, t0, parse speed) is kept."""
    p = params or EventParams()
    _, doc = load_events(events_json)
    sig = Signals.load(signals_npz)
    res = ParseResult(doc["source"], detect_events(sig, p), sig, p, dict(doc["info"], redetected=True))
    write_result(res, events_json)
    return res


def load_events(path: str | Path) -> tuple[list[Event], dict[str, Any]]:
    d = json.loads(Path(path).read_text())
    if d.get("format") != FORMAT:
        raise EventParseError(f"{path}: not a {FORMAT} file")
    return [Event.from_json(e) for e in d["events"]], d
