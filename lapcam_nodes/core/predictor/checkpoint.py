"""The model file: one torch file with weights, config, strategy list and provenance.

Loaded with ``torch.load(weights_only=True)``: only tensors and plain containers, so a
model file cannot run code. The strategies (id -> name) and the knowledge-base hash are
stored beside the weights, so the node can refuse a model mined from another knowledge
base (its strategy ids would mean something else).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch

from .model import DirectionModel, ModelConfig

FORMAT = "lapcam-direction-model/1"


def kb_hash(kb: dict[str, Any]) -> str:
    """The strategy knowledge base's content hash: what a model file records and the node checks
    against the knowledge base it is given (the miner writes it with the base)."""
    body = {k: v for k, v in kb.items() if k != "provenance"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def save_model_file(path: str | Path, model: DirectionModel, strategies: list[str],
                    meta: dict[str, Any] | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save({"format": FORMAT, "config": model.cfg.to_dict(), "strategies": list(strategies),
                "meta": dict(meta or {}), "state_dict": state}, path)
    return path


def read_model_file(path: str | Path) -> dict[str, Any]:
    blob = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    return blob


def load_model_file(path: str | Path, quantize: str = "none") -> tuple[DirectionModel, dict[str, Any]]:
    """(model in eval mode, the file's dict without weights). ``quantize="int8"``: dynamic
    int8 quantisation of the linear layers (CPU inference)."""
    blob = read_model_file(path)
    cfg = ModelConfig.from_dict(blob["config"])
    if len(blob["strategies"]) != cfg.n_strategies:
        raise ValueError(f"{path}: {len(blob['strategies'])} strategy names for {cfg.n_strategies} classes")
    model = DirectionModel(cfg)
    model.load_state_dict(blob["state_dict"])
    model.eval()
    if quantize == "int8":
        model = quantize_int8(model)
    elif quantize not in ("", "none"):
        raise ValueError(f"quantize: {quantize!r} (none | int8)")
    info = {k: v for k, v in blob.items() if k != "state_dict"}
    return model, info


def quantize_int8(model: DirectionModel) -> DirectionModel:
    """Dynamic int8 quantisation of nn.Linear (weights int8, activations quantised on the fly)."""
    from torch.ao.quantization import quantize_dynamic

    enc = model.encoder
    if hasattr(enc, "lm") and hasattr(enc.lm, "merge_and_unload"):
        enc.lm = enc.lm.merge_and_unload()     # fold LoRA into q/v first: peft's layers do not quantise
    q = quantize_dynamic(model, {torch.nn.Linear}, dtype=torch.qint8)
    q.cfg = model.cfg
    return q
