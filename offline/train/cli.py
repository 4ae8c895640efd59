"""python -m offline.train --dataset DIR --backbone cnn|qwen [--out DIR] [--epochs N] [--resume] ...

Several processes: ``torchrun --standalone --nproc_per_node 2 -m offline.train ...`` (gloo on CPU,
nccl on GPUs). Every TrainConfig field is a flag (``--image-size 96x128``).
"""
from __future__ import annotations

import argparse
from dataclasses import fields

from .config import TrainConfig


def parse(argv=None) -> TrainConfig:
    d = TrainConfig()
    ap = argparse.ArgumentParser(prog="python -m offline.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        v = getattr(d, f.name)
        if isinstance(v, bool):
            ap.add_argument(flag, action=argparse.BooleanOptionalAction, default=v)
        elif isinstance(v, tuple):
            ap.add_argument(flag, default="x".join(map(str, v)), help="HxW")
        else:
            ap.add_argument(flag, type=type(v), default=v, required=f.name == "dataset")
    a = vars(ap.parse_args(argv))
    a["image_size"] = tuple(int(x) for x in str(a["image_size"]).lower().split("x"))
    if a["backbone"] not in ("cnn", "qwen"):
        ap.error("--backbone: cnn | qwen")
    return TrainConfig(**a)


def main(argv=None) -> int:
    from .loop import train

    train(parse(argv))
    return 0
