"""Dataset access for training: the split's frames resized once into memory, labels as tensors.

The supervision dataset (``offline.mining.dataset``) stores full frames; the model eats
small ones, so every frame is resized once (cv2 INTER_AREA, the same area filter the model
applies itself) instead of every epoch. Augmentation: photometric jitter, and optionally
mirrors with the label mirrored too (left-right negates du, up-down dv: the miner's pan is in
image axes). A shift would move the instrument without a label to match, so there is none.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from offline.mining.dataset import SupervisionDataset

# One voice word per (axis, direction) for the optional language input (voice_commands' words).
VOICE_WORD = {(0, -1): "left", (0, 1): "right", (1, -1): "up", (1, 1): "down", (2, 1): "closer", (2, -1): "back"}


class FrameSet(torch.utils.data.Dataset):
    """(image 3 x H x W uint8, strategy id, direction classes d + 1, row index) for one split."""

    def __init__(self, root: str | Path, split: str | None, size: tuple[int, int], kept_only: bool = True) -> None:
        import cv2

        src = SupervisionDataset(root, split=split, kept_only=kept_only)
        self.rows = src.rows
        h, w = size
        imgs = np.empty((len(self.rows), 3, h, w), np.uint8)
        for i, r in enumerate(self.rows):
            f = np.asarray(src._array(r["frame_file"])[r["frame_index"]])
            if f.shape[:2] != (h, w):
                f = cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA)
            imgs[i] = f.transpose(2, 0, 1)
        self.images = torch.from_numpy(imgs)
        self.strategy = torch.tensor([int(r["strategy_id"]) for r in self.rows], dtype=torch.long)
        self.direction = torch.tensor([[r["du"] + 1, r["dv"] + 1, r["dz"] + 1] for r in self.rows],
                                      dtype=torch.long).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int, torch.Tensor, int]:
        return self.images[i], int(self.strategy[i]), self.direction[i], i


def photometric(x: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """Brightness, contrast, per-channel gain and noise on a uint8 batch (returns float 0-255)."""
    b = x.shape[0]
    x = x.float()
    gain = 1.0 + 0.25 * (torch.rand(b, 1, 1, 1, generator=g) - 0.5)
    chan = 1.0 + 0.1 * (torch.rand(b, 3, 1, 1, generator=g) - 0.5)
    bias = 20.0 * (torch.rand(b, 1, 1, 1, generator=g) - 0.5)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    contrast = 1.0 + 0.3 * (torch.rand(b, 1, 1, 1, generator=g) - 0.5)
    x = (x - mean) * contrast + mean
    x = x * gain * chan + bias + 3.0 * torch.randn(x.shape, generator=g)
    return x.clamp(0, 255)


def mirror(x: torch.Tensor, strategy: torch.Tensor, direction: torch.Tensor, share: float,
           g: torch.Generator, axis: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mirror ``share`` of a batch, left-right (axis 0: du) or up-down (axis 1: dv): the image,
    that axis's label (classes d + 1: c -> 2 - c), and the strategy label set to -100 (ignored
    by the loss): a knowledge-base strategy carries a direction prototype, whose mirror need
    not be a strategy of the base."""
    if share <= 0.0:
        return x, strategy, direction
    m = torch.rand(x.shape[0], generator=g) < share
    if not bool(m.any()):
        return x, strategy, direction
    x, strategy, direction = x.clone(), strategy.clone(), direction.clone()
    x[m] = x[m].flip(-1 if axis == 0 else -2)
    direction[m, axis] = 2 - direction[m, axis]
    strategy[m] = -100
    return x, strategy, direction


def voice_texts(direction: torch.Tensor, share: float, g: torch.Generator) -> list[str | None]:
    """For ``share`` of the samples, the voice word of one of their non-zero axes (else None)."""
    out: list[str | None] = []
    for d in direction.tolist():
        words = [VOICE_WORD[(j, c - 1)] for j, c in enumerate(d) if c != 1]
        if words and float(torch.rand(1, generator=g)) < share:
            out.append(words[int(torch.randint(len(words), (1,), generator=g))])
        else:
            out.append(None)
    return out


def class_weights(direction: torch.Tensor, mode: str) -> list[torch.Tensor] | None:
    """Per-axis class weights from the label counts (``sqrt``: 1/sqrt(freq), normalised to mean 1)."""
    if mode == "none":
        return None
    out = []
    for j in range(direction.shape[1]):
        n = torch.bincount(direction[:, j], minlength=3).float().clamp(min=1.0)
        w = (1.0 / n.sqrt()) if mode == "sqrt" else (1.0 / n)
        out.append(w * 3 / w.sum())
    return out


def dataset_meta(root: str | Path) -> dict[str, Any]:
    import json

    return json.loads((Path(root) / "dataset.json").read_text())
