"""Strategy mining (paper Sections III-B..D): attributed event graph, WSBGC, knowledge base, dataset.

events (offline/events, lapcam-events/1) -> features.py (normalisation fitted once)
-> graph.py (A, X, S) -> wsbgc.py (WSBGC estimator: selfexpress.py, gaae.py, snmf.py)
-> knowledge_base.py (prototypes, names, directions) -> dataset.py (frames + labels).
``python -m offline.mining run`` does it all (pipeline.py); docs/mining.md has the
choices and the measured figures.  Never imports sim/: truth sidecars are read as
JSON by labels.py (evaluation only).
"""
from .features import EventTable, FeatureScaler, load_event_files
from .graph import EventGraph, build_graph, masked_cosine_knn, temporal_adjacency
from .knowledge_base import build_knowledge_base, direction_labels
from .miner import StrategyMiner
from .params import MiningParams
from .wsbgc import WSBGC

__all__ = ["EventTable", "FeatureScaler", "load_event_files", "EventGraph", "build_graph", "masked_cosine_knn",
           "temporal_adjacency", "build_knowledge_base", "direction_labels", "StrategyMiner", "MiningParams",
           "WSBGC"]
