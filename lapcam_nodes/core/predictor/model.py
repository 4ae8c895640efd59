"""The two-head direction model (paper Section III-E) behind one interface.

``DirectionModel(images, text=None) -> (strategy_logits B x K, dir_logits B x 3 x 3)``:
a visual encoder Phi gives h_t (B x D); a strategy head W_s h_t and one direction head
per axis (u, v, z; classes ordered -1, 0, +1). Loss L = L_dir + lambda_s L_str with L_dir
the mean of the three per-axis cross-entropies (``direction_loss``).

Two backbones:
* ``cnn``: a compact CNN in plain torch (coordinate channels in, a coarse spatial grid out,
  so the head sees *where* the instrument is, which the direction depends on);
* ``qwen``: the Qwen2.5-VL architecture (transformers), tiny and from scratch here, or real
  weights from a local folder; LoRA (peft) on the language model's q/v projections; the
  heads read the masked mean of the last hidden state; the surgeon's last voice text is
  an optional language input after the image tokens.
Images enter as uint8 or float in [0, 255], B x 3 x H x W RGB; the model resizes to its
own ``image_size`` so callers never need to know it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

AXES = ("u", "v", "z")
#: Qwen2-VL / CLIP image normalisation (what real Qwen2.5-VL weights expect).
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


@dataclass
class ModelConfig:
    """Everything needed to rebuild a model from its file (stored beside the weights)."""

    backbone: str = "cnn"                      # "cnn" | "qwen"
    n_strategies: int = 12
    image_size: tuple[int, int] = (96, 128)    # model input H, W
    dropout: float = 0.1
    # cnn
    cnn_widths: tuple[int, ...] = (24, 48, 64, 96, 128)
    cnn_grid: tuple[int, int] = (3, 4)         # pooled spatial grid before the projection
    embed_dim: int = 128
    # qwen (tiny from-scratch defaults; ignored where pretrained_path is given)
    qwen_hidden: int = 64
    qwen_layers: int = 2
    qwen_heads: int = 4
    qwen_kv_heads: int = 2
    qwen_vision_depth: int = 2
    qwen_vision_hidden: int = 64
    qwen_patch: int = 14
    text_max_tokens: int = 8
    pretrained_path: str = ""                  # local folder with real Qwen2.5-VL weights
    train_base: bool = True                    # from scratch: train everything; pretrained: LoRA + heads
    lora_r: int = 16
    lora_alpha: int = 32
    lora_dropout: float = 0.05
    lora_targets: tuple[str, ...] = ("q_proj", "v_proj")
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        names = set(cls.__dataclass_fields__)
        kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
        return cls(**kw)


def _to_float(images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """uint8/float [0, 255] B x 3 x H x W -> float [0, 1] at ``size`` (area resize: no aliasing)."""
    x = images.float() / 255.0
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=tuple(size), mode="area")
    return x


class CnnEncoder(nn.Module):
    """Five stride-2 conv blocks on RGB + (x, y) coordinate maps, pooled to a coarse grid."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        layers, c_in = [], 5
        for c in cfg.cnn_widths:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True),
                       nn.Conv2d(c, c, 3, padding=1, groups=max(1, c // 16), bias=False), nn.BatchNorm2d(c),
                       nn.ReLU(inplace=True)]
            c_in = c
        self.features = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(cfg.cnn_grid)
        self.proj = nn.Sequential(nn.Flatten(), nn.Dropout(cfg.dropout),
                                  nn.Linear(c_in * cfg.cnn_grid[0] * cfg.cnn_grid[1], cfg.embed_dim),
                                  nn.ReLU(inplace=True))
        self.size = tuple(cfg.image_size)
        self.register_buffer("mean", torch.tensor([0.5, 0.4, 0.4]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1), persistent=False)
        self.dim = cfg.embed_dim

    def forward(self, images: torch.Tensor, text: Sequence[str] | None = None) -> torch.Tensor:
        x = (_to_float(images, self.size) - self.mean) / self.std
        b, _, h, w = x.shape
        yy = torch.linspace(-1, 1, h, device=x.device).view(1, 1, h, 1).expand(b, 1, h, w)
        xx = torch.linspace(-1, 1, w, device=x.device).view(1, 1, 1, w).expand(b, 1, h, w)
        return self.proj(self.pool(self.features(torch.cat([x, xx, yy], 1))))


class DirectionModel(nn.Module):
    """Encoder Phi + strategy head + three direction heads (paper eqs. for s_hat, p_hat^(j))."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        if cfg.backbone == "cnn":
            self.encoder: nn.Module = CnnEncoder(cfg)
        elif cfg.backbone == "qwen":
            from .qwen import QwenEncoder

            self.encoder = QwenEncoder(cfg)
        else:
            raise ValueError(f"unknown backbone {cfg.backbone!r} (cnn | qwen)")
        d = self.encoder.dim
        self.strategy_head = nn.Linear(d, cfg.n_strategies)
        self.direction_head = nn.Linear(d, 3 * len(AXES))

    @property
    def uses_text(self) -> bool:
        return self.cfg.backbone == "qwen"

    def forward(self, images: torch.Tensor, text: Sequence[str] | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(images, text)
        return self.strategy_head(h), self.direction_head(h).view(-1, len(AXES), 3)


def direction_loss(strategy_logits: torch.Tensor, dir_logits: torch.Tensor, strategy: torch.Tensor,
                   direction: torch.Tensor, lambda_s: float = 0.5,
                   axis_weights: Sequence[torch.Tensor] | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """L = (1/3) sum_j CE(d*_j, p_hat_j) + lambda_s CE(s*, s_hat); ``direction`` holds classes d + 1.

    ``axis_weights``: optional per-axis class weights (3 each) against class imbalance.
    A strategy label of -100 is ignored (a mirrored training sample); none left: L_str = 0."""
    per_axis = []
    for j in range(len(AXES)):
        w = None if axis_weights is None else axis_weights[j]
        per_axis.append(F.cross_entropy(dir_logits[:, j], direction[:, j], weight=w))
    l_dir = torch.stack(per_axis).mean()
    known = strategy >= 0
    l_str = (F.cross_entropy(strategy_logits[known], strategy[known]) if bool(known.any())
             else strategy_logits.sum() * 0.0)
    loss = l_dir + lambda_s * l_str
    return loss, {"loss": float(loss.detach()), "l_dir": float(l_dir.detach()), "l_str": float(l_str.detach())}


def build_model(cfg: ModelConfig) -> DirectionModel:
    return DirectionModel(cfg)


def n_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
