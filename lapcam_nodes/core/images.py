"""The one check every image consumer runs before it looks at pixels.

Why strict: a silently misread image (a float frame in 0..255, a 4-channel buffer, a
thumbnail) would steer the arm toward nonsense; a clear ValueError is logged and the
frame rejected instead. ROS messages are checked first by lapcam_nodes.image_codec.
"""
from __future__ import annotations

import numpy as np

#: float frames may overshoot [0, 1] by this much (resampling ringing) and are clipped
FLOAT_TOLERANCE = 1e-3


def check_pixels(img: object, min_side: int, grey_ok: bool = False) -> np.ndarray:
    """uint8 as given, or a finite float frame in [0, 1] as float32 0..255.

    Shape H x W x 3 (RGB), or H x W (and H x W x 1) where ``grey_ok``; both sides at least
    ``min_side`` px."""
    if not isinstance(img, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(img).__name__}")
    if grey_ok and img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if not ((img.ndim == 3 and img.shape[2] == 3) or (grey_ok and img.ndim == 2)):
        raise ValueError(f"image must be HxWx3{' or HxW' if grey_ok else ' RGB'}, got shape {img.shape}")
    h, w = img.shape[:2]
    if h < min_side or w < min_side:
        raise ValueError(f"image too small: {w}x{h}, need at least {min_side}x{min_side}")
    if img.dtype == np.uint8:
        return img
    if np.issubdtype(img.dtype, np.floating):
        if not np.all(np.isfinite(img)):
            raise ValueError("float image contains NaN or Inf")
        lo, hi = float(img.min()), float(img.max())
        if lo < -FLOAT_TOLERANCE or hi > 1.0 + FLOAT_TOLERANCE:
            raise ValueError(f"float image must be in [0, 1], got range [{lo:.3g}, {hi:.3g}]")
        return np.clip(img.astype(np.float32) * 255.0, 0.0, 255.0)
    raise ValueError(f"image dtype must be uint8 or float in [0, 1], got {img.dtype}")


def as_rgb8(img: object, min_side: int = 16) -> np.ndarray:
    """A contiguous H x W x 3 uint8 RGB frame (float frames rounded), or ValueError."""
    px = check_pixels(img, min_side)
    if px.dtype != np.uint8:
        px = (px + 0.5).astype(np.uint8)
    return np.ascontiguousarray(px)
