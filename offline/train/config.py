"""Training settings: one dataclass, every field a CLI flag (``offline.train.cli``)."""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class TrainConfig:
    dataset: str = ""
    out: str = "out/train"
    backbone: str = "cnn"                  # cnn | qwen
    epochs: int = 12
    batch_size: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-4
    dropout: float = 0.1                   # before the embedding projection (cnn)
    lambda_s: float = 0.5                  # L = L_dir + lambda_s L_str (paper)
    class_weights: str = "sqrt"            # none | sqrt | inv: per-axis class weights from the train split
    image_size: tuple[int, int] = (0, 0)   # (0, 0): the backbone's default
    voice_aug: float = 0.0                 # qwen: share of samples given a voice text matching their label
    augment: bool = True                   # photometric jitter
    mirror: float = 0.0                    # share of training samples mirrored left-right, du negated
    mirror_v: float = 0.0                  # share mirrored up-down, dv negated
    seed: int = 0
    device: str = "auto"                   # auto | cpu | cuda
    workers: int = 0
    threads: int = 0                       # torch threads per process (0: torch's default)
    resume: bool = False
    stop_after: int = 0                    # >0: end this run after that many epochs (as if interrupted)
    progress: bool = True
    max_batches: int = 0                   # >0: cap batches per epoch (smoke tests)
    knowledge_base: str = ""               # for provenance (hash); the dataset.json names it too
    eval_split: str = "test"               # split of the final evaluation (val picks the best epoch)

    def to_dict(self) -> dict:
        return asdict(self)
