"""Real recordings for tests, benchmarks and plots: a video file as RGB frames, and frames
in the black bars of another aspect ratio."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def read_rgb_frames(path: str | Path, limit: int | None = None) -> tuple[list[np.ndarray], float]:
    """All (or the first ``limit``) frames as (H, W, 3) uint8 RGB, and the file's frame rate."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"cannot open video {path}")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 30.0)
    frames: list[np.ndarray] = []
    try:
        while limit is None or len(frames) < limit:
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    return frames, fps


def in_bars(img: np.ndarray, aspect: float, height: int) -> tuple[np.ndarray, float, int, int]:
    """The picture scaled into a black frame of another aspect ratio, as a scope tower records a
    5:4 picture in a 16:9 stream: (frame, scale, x offset, y offset of the picture)."""
    h, w = img.shape[:2]
    out = np.zeros((height, int(round(height * aspect)), 3), np.uint8)
    s = min(out.shape[0] / h, out.shape[1] / w)
    pic = cv2.resize(img, (int(w * s), int(h * s)), interpolation=cv2.INTER_AREA)
    y, x = (out.shape[0] - pic.shape[0]) // 2, (out.shape[1] - pic.shape[1]) // 2
    out[y:y + pic.shape[0], x:x + pic.shape[1]] = pic
    return out, s, x, y
