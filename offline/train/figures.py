"""Training figures (PNG, matplotlib Agg): loss / accuracy curves, wall time per epoch,
confusion matrices. Every figure is drawn from the metrics a run wrote, never by hand."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lapcam_nodes.core.predictor import AXES

CLASS_NAMES = ("-1", "0", "+1")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def curves(history: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    plt = _plt()
    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].plot(ep, [h["train_loss"] for h in history], "o-", label="train L")
    ax[0].plot(ep, [h["val"]["loss"] for h in history], "s-", label="val L")
    ax[0].plot(ep, [h["val"]["l_dir"] for h in history], "s--", label="val L_dir")
    ax[0].set_xlabel("epoch")
    ax[0].set_title("loss")
    ax[0].legend()
    for a in AXES:
        ax[1].plot(ep, [h["val"][f"acc_{a}"] for h in history], "o-", label=f"val acc {a}")
    ax[1].plot(ep, [h["val"]["acc_strategy"] for h in history], "k--", label="val acc strategy")
    ax[1].axhline(0.85, color="grey", lw=0.8, ls=":")
    ax[1].set_ylim(0, 1)
    ax[1].set_xlabel("epoch")
    ax[1].set_title("accuracy (val)")
    ax[1].legend(fontsize=7)
    ax[2].bar(ep, [h["wall_s"] for h in history], color="tab:gray")
    ax[2].set_xlabel("epoch")
    ax[2].set_ylabel("s")
    ax[2].set_title("wall time per epoch")
    return _save(plt, fig, path, title)


def _save(plt, fig, path: str | Path, title: str) -> Path:
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _matrix(ax, c: np.ndarray, labels: Sequence[str], title: str) -> None:
    c = np.asarray(c, float)
    norm = c / np.maximum(c.sum(1, keepdims=True), 1)
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(labels)), labels, fontsize=7, rotation=90 if len(labels) > 3 else 0)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    if len(labels) <= 3:
        for i in range(c.shape[0]):
            for j in range(c.shape[1]):
                ax.text(j, i, f"{int(c[i, j])}\n{100 * norm[i, j]:.0f}%", ha="center", va="center", fontsize=8,
                        color="white" if norm[i, j] > 0.5 else "black")


def confusions(metrics: dict[str, Any], strategies: Sequence[str], path: str | Path, title: str = "") -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(16, 4.4), gridspec_kw={"width_ratios": [1, 1, 1, 1.6]})
    for j, a in enumerate(AXES):
        _matrix(ax[j], metrics[f"confusion_{a}"], CLASS_NAMES,
                f"d_{a}: acc {metrics[f'acc_{a}']:.3f}, macro-F1 {metrics[f'f1_{a}']:.3f}")
    if "confusion_strategy" in metrics:
        _matrix(ax[3], metrics["confusion_strategy"], list(strategies), f"strategy: acc {metrics['acc_strategy']:.3f}")
    return _save(plt, fig, path, title)
