"""The training loop: seeded, resumable, one process or several (torchrun, DDP).

Under torchrun (WORLD_SIZE > 1) every process trains on its shard of the training split
(DistributedSampler) and DDP averages the gradients (gloo on CPU, nccl on GPUs); rank 0
alone evaluates, writes checkpoints, the model file, metrics and figures. Files in ``out``:
  last.pt        everything to resume (model, optimiser, schedule, epoch, history, RNG)
  model.pt       the best epoch on the validation split, as a product model file
  metrics.json   history (loss, val metrics, wall time per epoch) + final evaluation
  curves.png, confusion_<split>.png
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import random
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lapcam_nodes.core.predictor import ModelConfig, build_model, direction_loss, save_model_file
from lapcam_nodes.core.predictor.model import n_parameters
from offline.provenance import git_commit as _git_commit

from . import figures
from .config import TrainConfig
from .data import FrameSet, class_weights, dataset_meta, mirror, photometric, voice_texts
from .evaluate import direction_metrics

DEFAULT_SIZE = {"cnn": (96, 128), "qwen": (112, 140)}


def seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def git_commit() -> str:
    """HEAD, '+dirty' with uncommitted changes to the predictor or its training code."""
    return _git_commit("lapcam_nodes/core/predictor", "offline/train")


def dataset_hash(root: str | Path) -> str:
    """sha256 of index.csv, dataset.json and the frame files' names and sizes (labels + layout)."""
    root = Path(root)
    h = hashlib.sha256()
    for name in ("index.csv", "dataset.json"):
        h.update((root / name).read_bytes())
    for f in sorted((root / "frames").glob("*.npy")):
        h.update(f"{f.name}:{f.stat().st_size}".encode())
    return h.hexdigest()[:16]


class Dist:
    """Process group of a torchrun launch (or a single process)."""

    def __init__(self, device: str) -> None:
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        want_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
        if want_cuda:
            torch.cuda.set_device(self.local_rank)
            self.device = torch.device("cuda", self.local_rank)
        else:
            self.device = torch.device("cpu")
        if self.world > 1:
            import torch.distributed as dist

            dist.init_process_group("nccl" if want_cuda else "gloo")

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()

    def mean(self, x: float) -> float:
        if self.world == 1:
            return x
        import torch.distributed as dist

        t = torch.tensor([x], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item()) / self.world

    def close(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.destroy_process_group()


@torch.no_grad()
def evaluate_set(model: torch.nn.Module, data: FrameSet, device: torch.device, lambda_s: float,
                 n_strategies: int, batch: int = 128) -> dict[str, Any]:
    model.eval()
    s_all, d_all, losses = [], [], {"loss": 0.0, "l_dir": 0.0, "l_str": 0.0}
    for i in range(0, len(data), batch):
        x = data.images[i:i + batch].to(device)
        st, dt = data.strategy[i:i + batch].to(device), data.direction[i:i + batch].to(device)
        s, d = model(x)
        _, parts = direction_loss(s, d, st, dt, lambda_s)
        for k in losses:
            losses[k] += parts[k] * len(x)
        s_all.append(s.argmax(-1).cpu())
        d_all.append(d.argmax(-1).cpu())
    m = direction_metrics(data.direction.numpy(), torch.cat(d_all).numpy(), data.strategy.numpy(),
                          torch.cat(s_all).numpy(), n_strategies)
    m.update({k: v / max(1, len(data)) for k, v in losses.items()})
    return m


def _schedule(opt: torch.optim.Optimizer, total: int) -> torch.optim.lr_scheduler.LambdaLR:
    warm = max(1, total // 20)
    return torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 * (1 + math.cos(math.pi * min(1.0, s / max(1, total)))))


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Train, evaluate, write ``cfg.out``; returns the final metrics (rank 0; {} elsewhere)."""
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    dist = Dist(cfg.device)
    try:
        return _train(cfg, dist)
    finally:
        dist.close()


def _train(cfg: TrainConfig, dist: Dist) -> dict[str, Any]:
    out = Path(cfg.out)
    if dist.main:
        out.mkdir(parents=True, exist_ok=True)
    seed_all(cfg.seed)
    meta = dataset_meta(cfg.dataset)
    strategies = [s["name"] for s in sorted(meta["strategies"], key=lambda s: int(s["id"]))]
    size = tuple(cfg.image_size) if cfg.image_size[0] > 0 else DEFAULT_SIZE[cfg.backbone]
    mcfg = ModelConfig(backbone=cfg.backbone, n_strategies=len(strategies), image_size=size, dropout=cfg.dropout)
    model = build_model(mcfg).to(dist.device)
    train_set = FrameSet(cfg.dataset, "train", size)
    val_set = FrameSet(cfg.dataset, "val", size) if dist.main else None
    weights = class_weights(train_set.direction, cfg.class_weights)
    weights = None if weights is None else [w.to(dist.device) for w in weights]
    ddp = model
    if dist.world > 1:
        from torch.nn.parallel import DistributedDataParallel

        ddp = DistributedDataParallel(model, device_ids=[dist.local_rank] if dist.device.type == "cuda" else None)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sampler = torch.utils.data.distributed.DistributedSampler(
        train_set, num_replicas=dist.world, rank=dist.rank, shuffle=True, seed=cfg.seed, drop_last=False)
    loader = torch.utils.data.DataLoader(train_set, batch_size=cfg.batch_size, sampler=sampler,
                                         num_workers=cfg.workers, drop_last=len(train_set) > cfg.batch_size * dist.world)
    per_epoch = len(loader) if cfg.max_batches <= 0 else min(len(loader), cfg.max_batches)
    sched = _schedule(opt, cfg.epochs * per_epoch)
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + dist.rank)
    history: list[dict[str, Any]] = []
    start, best = 0, -1.0
    last = out / "last.pt"
    if cfg.resume and last.is_file():
        ck = torch.load(last, map_location="cpu", weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        sched.load_state_dict(ck["sched"])
        start, history, best = ck["epoch"], ck["history"], ck["best"]
        gen.set_state(ck["gen"][dist.rank] if dist.rank < len(ck["gen"]) else ck["gen"][0])
        torch.set_rng_state(ck["torch_rng"])
        if dist.main:
            print(f"resumed from {last} after epoch {start}", flush=True)
    prov = {"dataset": str(Path(cfg.dataset).resolve()), "dataset_hash": dataset_hash(cfg.dataset),
            "kb_hash": meta.get("kb_hash", ""), "knowledge_base": cfg.knowledge_base,
            "dataset_code_version": meta.get("code_version", ""), "git_commit": git_commit(),
            "command": " ".join([Path(sys.executable).name, "-m", "offline.train"] + sys.argv[1:]),
            "train": cfg.to_dict(), "world_size": dist.world, "device": str(dist.device),
            "torch": str(torch.__version__), "parameters": n_parameters(model),
            "trainable_parameters": n_parameters(model, True)}
    if cfg.knowledge_base:
        from lapcam_nodes.core.predictor import kb_hash

        prov["kb_hash_file"] = kb_hash(json.loads(Path(cfg.knowledge_base).read_text()))
    progress = cfg.progress and dist.main
    end = cfg.epochs if cfg.stop_after <= 0 else min(cfg.epochs, start + cfg.stop_after)
    for epoch in range(start, end):
        sampler.set_epoch(epoch)
        ddp.train()
        t0, tot, n = time.perf_counter(), 0.0, 0
        it = loader
        if progress:
            from tqdm import tqdm

            it = tqdm(loader, total=per_epoch, desc=f"epoch {epoch + 1}/{cfg.epochs}", leave=False, file=sys.stderr)
        for b, (x, s, d, _idx) in enumerate(it):
            if b >= per_epoch:
                break
            x, s, d = mirror(x, s, d, cfg.mirror, gen)
            x, s, d = mirror(x, s, d, cfg.mirror_v, gen, axis=1)
            xf = photometric(x, gen) if cfg.augment else x.float()
            text = voice_texts(d, cfg.voice_aug, gen) if (cfg.backbone == "qwen" and cfg.voice_aug > 0) else None
            s_logits, d_logits = ddp(xf.to(dist.device), text)
            loss, parts = direction_loss(s_logits, d_logits, s.to(dist.device), d.to(dist.device), cfg.lambda_s, weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            tot += parts["loss"] * len(x)
            n += len(x)
            if progress:
                it.set_postfix(loss=f"{parts['loss']:.3f}")
        train_loss = dist.mean(tot / max(1, n))
        samples = int(dist.mean(float(n)) * dist.world)
        wall = time.perf_counter() - t0
        if dist.main:
            val = evaluate_set(model, val_set, dist.device, cfg.lambda_s, len(strategies))
            h = {"epoch": epoch + 1, "train_loss": train_loss, "wall_s": round(wall, 2), "samples": samples,
                 "samples_per_rank": n, "lr": sched.get_last_lr()[0],
                 "val": {k: v for k, v in val.items() if not k.startswith("confusion")}}
            history.append(h)
            score = val["acc_mean"] + 0.25 * val["acc_strategy"]
            if score > best:
                best = score
                save_model_file(out / "model.pt", model, strategies, {**prov, "epoch": epoch + 1, "val": h["val"]})
            torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                        "epoch": epoch + 1, "history": history, "best": best, "gen": [gen.get_state()] * dist.world,
                        "torch_rng": torch.get_rng_state(), "config": cfg.to_dict()}, last)
            print(f"epoch {epoch + 1}: train L {train_loss:.3f} | val L {val['loss']:.3f} acc u/v/z "
                  f"{val['acc_u']:.3f}/{val['acc_v']:.3f}/{val['acc_z']:.3f} strategy {val['acc_strategy']:.3f} "
                  f"| {wall:.1f} s", flush=True)
        dist.barrier()
    result: dict[str, Any] = {}
    if dist.main:
        result = finish(cfg, out, history, strategies, prov, size, dist.device)
    dist.barrier()
    return result


def finish(cfg: TrainConfig, out: Path, history: list, strategies: list[str], prov: dict, size, device) -> dict:
    """Best model on the evaluation split; metrics.json and figures."""
    from lapcam_nodes.core.predictor import load_model_file

    model, info = load_model_file(out / "model.pt")
    model.to(device)
    ev = FrameSet(cfg.dataset, cfg.eval_split, size)
    m = evaluate_set(model, ev, device, cfg.lambda_s, len(strategies))
    res = {"provenance": prov, "best_epoch": info["meta"].get("epoch"), "history": history,
           "eval_split": cfg.eval_split, "eval": m, "strategies": strategies,
           "wall_s_per_epoch": [h["wall_s"] for h in history]}
    (out / "metrics.json").write_text(json.dumps(res, indent=1))
    tag = f"{cfg.backbone} ({prov['parameters']} params), {Path(cfg.dataset).name}"
    if history:
        figures.curves(history, out / "curves.png", f"training: {tag}")
    figures.confusions(m, strategies, out / f"confusion_{cfg.eval_split}.png", f"{cfg.eval_split} split: {tag}")
    print(f"{cfg.eval_split}: acc u/v/z {m['acc_u']:.3f}/{m['acc_v']:.3f}/{m['acc_z']:.3f} macro-F1 "
          f"{m['f1_u']:.3f}/{m['f1_v']:.3f}/{m['f1_z']:.3f} strategy {m['acc_strategy']:.3f} -> {out}", flush=True)
    return res
