"""Training and evaluation of the direction predictor (``python -m offline.train``).

The model itself (architecture, model file, inference) is product code in
``lapcam_nodes.core.predictor``; this package only fits it to a supervision dataset
(``offline.mining.dataset``) and measures it. Never imports ``sim``.
"""
from .config import TrainConfig

__all__ = ["TrainConfig"]
