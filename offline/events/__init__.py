"""Offline event parsing (paper, Section III-A and Appendix A).

Bag -> per-frame signals (signals.py) -> events e_k = (type, t_s, t_e, x_k) from four
detectors (interaction.py, depth.py, visibility.py, contamination.py) -> x_k and the
hierarchical normalisation (representation.py).  ``python -m offline.events`` is the
command line (parse, parse-dir with Dask, evaluate, tune); docs/events.md has the
signals, parameters and measured figures.
"""
from .params import (ContaminationParams, DepthParams, EventParams, InteractionParams,
                     RepresentationParams, SignalParams, VisibilityParams)
from .parse import EventParseError, ParseResult, detect_events, find_bags, parse_bag, parse_video
from .representation import EVENT_TYPES, FEATURE_NAMES, Event, normalize
from .signals import SignalExtractor, Signals, extract_signals

__all__ = [
    "EventParams", "SignalParams", "InteractionParams", "DepthParams", "VisibilityParams",
    "ContaminationParams", "RepresentationParams",
    "EventParseError", "ParseResult", "parse_bag", "parse_video", "detect_events", "find_bags",
    "Event", "EVENT_TYPES", "FEATURE_NAMES", "normalize",
    "SignalExtractor", "Signals", "extract_signals",
]
