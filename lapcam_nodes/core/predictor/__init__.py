"""Strategy-supervised direction predictor (paper Section III-E), ROS-free.

``model``: the two-head model behind one interface (``DirectionModel``) and its two
backbones (a compact CNN, a Qwen2.5-VL-architecture vision-language backbone with LoRA);
``checkpoint``: the model file (weights + config + strategies + provenance);
``inference``: ``Predictor``, frame checks and the hold answer the node publishes.
Training lives in ``offline.train``; nothing here imports ``offline`` or ``sim``.
"""
from .model import AXES, DirectionModel, ModelConfig, build_model, direction_loss
from .checkpoint import kb_hash, load_model_file, save_model_file
from .inference import FrameCheck, Prediction, Predictor, PredictorSettings, check_frame

__all__ = ["AXES", "DirectionModel", "ModelConfig", "build_model", "direction_loss", "kb_hash",
           "load_model_file", "save_model_file", "FrameCheck", "Prediction", "Predictor", "PredictorSettings",
           "check_frame"]
