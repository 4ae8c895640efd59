"""Inference: frame checks, one prediction per frame, and the hold answer on bad input.

``Predictor`` never raises on input it is given: a missing or broken model file, a model
mined from another knowledge base, a frame of the wrong shape, a black or saturated frame
all give ``Prediction.hold(reason)``: direction (0, 0, 0), uniform (no-confidence)
probabilities, strategy id 255, and the reason for the log and the diagnostics.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

NO_STRATEGY = 255
UNIFORM = (1.0 / 3, 1.0 / 3, 1.0 / 3)


@dataclass
class PredictorSettings:
    """config/predictor.yaml keys (the node declares them with these defaults)."""

    model_path: str = "lapcam_nodes/models/direction_model.pt"
    knowledge_base: str = ""          # strategy KB the model must match ("" = do not check)
    quantize: str = "none"            # none | int8
    threads: int = 1                  # torch intra-op threads (leave cores to the controller)
    min_axis_prob: float = 0.7        # an axis whose top class is below this is held (0 = plain argmax);
    #                                   0.7: best mean accuracy on the validation split (docs/predictor.md)
    black_level: float = 8.0          # mean grey below this: black frame
    saturated_share: float = 0.9      # share of pixels >= 250 above this: saturated frame
    min_size: tuple[int, int] = (32, 32)


@dataclass
class FrameCheck:
    ok: bool
    reason: str = ""


def check_frame(rgb, s: PredictorSettings) -> FrameCheck:
    """Is this an image the model may act on? (H x W x 3 uint8, not black, not saturated)."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        return FrameCheck(False, f"not an H x W x 3 image: {getattr(rgb, 'shape', type(rgb).__name__)}")
    if rgb.dtype != np.uint8:
        return FrameCheck(False, f"dtype {rgb.dtype}, expected uint8")
    if rgb.shape[0] < s.min_size[0] or rgb.shape[1] < s.min_size[1]:
        return FrameCheck(False, f"image {rgb.shape[1]}x{rgb.shape[0]} too small")
    sub = rgb[::4, ::4]
    grey = sub.mean()
    if grey < s.black_level:
        return FrameCheck(False, f"black frame (mean {grey:.1f})")
    sat = float((sub.min(axis=2) >= 250).mean())
    if sat > s.saturated_share:
        return FrameCheck(False, f"saturated frame ({100 * sat:.0f} % of pixels at 250+)")
    return FrameCheck(True)


@dataclass
class Prediction:
    du: int
    dv: int
    dz: int
    prob_u: tuple[float, float, float]
    prob_v: tuple[float, float, float]
    prob_z: tuple[float, float, float]
    strategy_id: int
    strategy_name: str
    strategy_prob: float
    ok: bool = True
    reason: str = ""
    latency_ms: float = float("nan")
    extra: dict = field(default_factory=dict)

    @property
    def direction(self) -> tuple[int, int, int]:
        return self.du, self.dv, self.dz

    @classmethod
    def hold(cls, reason: str, latency_ms: float = float("nan")) -> "Prediction":
        return cls(0, 0, 0, UNIFORM, UNIFORM, UNIFORM, NO_STRATEGY, "", 0.0, ok=False, reason=reason,
                   latency_ms=latency_ms)


def knowledge_base_mismatch(info: dict, kb_path: str) -> str:
    """'' when the model's strategies are those of the KB at ``kb_path``, else why not."""
    from .checkpoint import kb_hash

    try:
        kb = json.loads(Path(kb_path).read_text())
        names = [s["name"] for s in sorted(kb["strategies"], key=lambda s: int(s["id"]))]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return f"knowledge base {kb_path} unreadable: {e}"
    if names != list(info.get("strategies", [])):
        return (f"model strategies ({len(info.get('strategies', []))}) do not match knowledge base "
                f"{kb_path} ({len(names)})")
    want = info.get("meta", {}).get("kb_hash")
    have = kb_hash(kb)
    if want and want != have:
        return f"model trained on knowledge base {want}, {kb_path} is {have}"
    return ""


class Predictor:
    """Model file -> ``predict(rgb, text)``. Load errors are kept (``error``), not raised."""

    def __init__(self, settings: PredictorSettings | None = None, root: str | Path | None = None) -> None:
        self.s = settings or PredictorSettings()
        self.root = Path(root) if root is not None else None
        self.model = None
        self.info: dict = {}
        self.error = ""
        self.load()

    def _path(self, p: str) -> Path:
        q = Path(p)
        return q if q.is_absolute() or self.root is None else self.root / q

    def load(self) -> bool:
        try:
            import torch

            from .checkpoint import load_model_file

            torch.set_num_threads(max(1, int(self.s.threads)))
            path = self._path(self.s.model_path)
            if not path.is_file():
                raise FileNotFoundError(f"model file {path} not found")
            model, info = load_model_file(path, self.s.quantize)
            if self.s.knowledge_base:
                why = knowledge_base_mismatch(info, str(self._path(self.s.knowledge_base)))
                if why:
                    raise ValueError(why)
            self.model, self.info, self.error = model, info, ""
            with torch.inference_mode():   # first call allocates; keep it out of the latency
                model(torch.zeros(1, 3, *model.cfg.image_size, dtype=torch.uint8))
            return True
        except Exception as e:  # noqa: BLE001 - any failure to load means hold, with the reason
            self.model, self.error = None, f"model not loaded: {e}"
            return False

    @property
    def strategies(self) -> list[str]:
        return list(self.info.get("strategies", []))

    def predict(self, rgb, text: str | None = None) -> Prediction:
        t0 = time.perf_counter()
        if self.model is None:
            return Prediction.hold(self.error or "model not loaded")
        chk = check_frame(rgb, self.s)
        if not chk.ok:
            return Prediction.hold(chk.reason, 1e3 * (time.perf_counter() - t0))
        try:
            import torch

            x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).unsqueeze(0)
            with torch.inference_mode():
                s_logits, d_logits = self.model(x, [text] if (text and self.model.uses_text) else None)
            ps = torch.softmax(s_logits[0], -1).numpy()
            pd = torch.softmax(d_logits[0], -1).numpy()
        except Exception as e:  # noqa: BLE001
            return Prediction.hold(f"inference failed: {e}", 1e3 * (time.perf_counter() - t0))
        d = [int(np.argmax(p)) - 1 if float(p.max()) >= self.s.min_axis_prob else 0 for p in pd]
        k = int(np.argmax(ps))
        names = self.strategies
        return Prediction(d[0], d[1], d[2], *(tuple(float(x) for x in p) for p in pd), k,
                          names[k] if k < len(names) else "", float(ps[k]),
                          latency_ms=1e3 * (time.perf_counter() - t0))
