"""Classification metrics of the predictor: per-axis accuracy and macro-F1, strategy accuracy,
confusion matrices. Plain numpy (sklearn's definitions: macro-F1 averages the per-class F1
over the classes present in truth or prediction)."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from lapcam_nodes.core.predictor import AXES


def confusion(y_true: np.ndarray, y_pred: np.ndarray, n: int) -> np.ndarray:
    c = np.zeros((n, n), np.int64)
    np.add.at(c, (np.asarray(y_true, int), np.asarray(y_pred, int)), 1)
    return c


def macro_f1(c: np.ndarray) -> float:
    tp = np.diag(c).astype(float)
    support, predicted = c.sum(1), c.sum(0)
    present = (support + predicted) > 0
    f1 = np.where(present, 2 * tp / np.maximum(support + predicted, 1), 0.0)
    return float(f1[present].mean()) if present.any() else float("nan")


def direction_metrics(d_true: np.ndarray, d_pred: np.ndarray, s_true: np.ndarray | None = None,
                      s_pred: np.ndarray | None = None, n_strategies: int = 0) -> dict[str, Any]:
    """d_*: N x 3 classes (d + 1). Returns accuracy / macro-F1 / confusion per axis, exact-match
    accuracy of the whole command, and strategy accuracy when given."""
    d_true, d_pred = np.asarray(d_true, int), np.asarray(d_pred, int)
    out: dict[str, Any] = {"n": int(len(d_true))}
    for j, ax in enumerate(AXES):
        c = confusion(d_true[:, j], d_pred[:, j], 3)
        out[f"acc_{ax}"] = float(np.trace(c) / max(1, c.sum()))
        out[f"f1_{ax}"] = macro_f1(c)
        out[f"confusion_{ax}"] = c.tolist()
    out["acc_mean"] = float(np.mean([out[f"acc_{a}"] for a in AXES]))
    out["f1_mean"] = float(np.mean([out[f"f1_{a}"] for a in AXES]))
    out["exact"] = float((d_true == d_pred).all(1).mean()) if len(d_true) else float("nan")
    if s_true is not None and s_pred is not None:
        s_true, s_pred = np.asarray(s_true, int), np.asarray(s_pred, int)
        out["acc_strategy"] = float((s_true == s_pred).mean()) if len(s_true) else float("nan")
        out["confusion_strategy"] = confusion(s_true, s_pred, max(n_strategies, int(max(s_true.max(), s_pred.max())) + 1)
                                              ).tolist()
    return out


@torch.no_grad()
def predict_all(model: torch.nn.Module, images: torch.Tensor, batch: int = 128, device: str = "cpu",
                text: list | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(strategy predictions, direction classes N x 3, direction probabilities N x 3 x 3)."""
    model.eval()
    s_out, d_out, p_out = [], [], []
    for i in range(0, len(images), batch):
        x = images[i:i + batch].to(device)
        s, d = model(x, None if text is None else text[i:i + batch])
        p = torch.softmax(d, -1)
        s_out.append(s.argmax(-1).cpu())
        d_out.append(d.argmax(-1).cpu())
        p_out.append(p.cpu())
    if not s_out:
        return np.zeros(0, int), np.zeros((0, 3), int), np.zeros((0, 3, 3))
    return torch.cat(s_out).numpy(), torch.cat(d_out).numpy(), torch.cat(p_out).numpy()
