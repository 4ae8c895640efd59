"""sensor_msgs/Image <-> NumPy, with the validation every image consumer needs.

A wrong encoding, size or buffer length must become a clear ValueError that the
node logs and rejects, never a crash and never a silently misread frame.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

_CHANNELS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4}


def check_image_msg(msg: Image, expect_size: tuple[int, int] | None = None) -> tuple[int, int, int, int]:
    """Check encoding, size and buffer length; return (height, width, channels, step)."""
    enc = msg.encoding.lower()
    if enc not in _CHANNELS:
        raise ValueError(f"unsupported image encoding '{msg.encoding}' (want one of {sorted(_CHANNELS)})")
    h, w, c = int(msg.height), int(msg.width), _CHANNELS[enc]
    if h <= 0 or w <= 0:
        raise ValueError(f"empty image {w}x{h}")
    if expect_size is not None and (w, h) != tuple(expect_size):
        raise ValueError(f"image is {w}x{h}, expected {expect_size[0]}x{expect_size[1]}")
    step = int(msg.step)
    if step < w * c:
        raise ValueError(f"row step {step} shorter than {w}x{c} bytes")
    if len(msg.data) != step * h:
        raise ValueError(f"buffer has {len(msg.data)} bytes, expected step*height = {step * h}")
    return h, w, c, step


def image_to_rgb(msg: Image, expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """Return an (H, W, 3) uint8 RGB copy of the message's pixels."""
    h, w, c, step = check_image_msg(msg, expect_size)
    data = msg.data
    data = np.frombuffer(data if isinstance(data, (bytes, bytearray)) else bytes(data), dtype=np.uint8) \
        if not isinstance(data, np.ndarray) else data.view(np.uint8)
    px = data.reshape(h, step)[:, : w * c].reshape(h, w, c)
    enc = msg.encoding.lower()
    if enc == "rgb8":
        return px.copy()
    if enc == "bgr8":
        return px[:, :, ::-1].copy()
    if enc == "mono8":
        return np.repeat(px, 3, axis=2)
    if enc == "rgba8":
        return px[:, :, :3].copy()
    return px[:, :, 2::-1].copy()  # bgra8


def rgb_to_image(rgb: np.ndarray, stamp, frame_id: str) -> Image:
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"need an (H, W, 3) uint8 array, got {rgb.dtype} {rgb.shape}")
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding = "rgb8"
    msg.is_bigendian = 0
    msg.step = 3 * msg.width
    msg.data = np.ascontiguousarray(rgb).tobytes()
    return msg


def camera_info(K: np.ndarray, width: int, height: int, stamp, frame_id: str) -> CameraInfo:
    """Pinhole CameraInfo without distortion (the rendered and rectified case)."""
    info = CameraInfo()
    info.header.stamp = stamp
    info.header.frame_id = frame_id
    info.width, info.height = int(width), int(height)
    info.distortion_model = "plumb_bob"
    info.d = [0.0] * 5
    info.k = [float(x) for x in np.asarray(K, dtype=float).reshape(9)]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P = np.zeros((3, 4))
    P[:, :3] = K
    info.p = [float(x) for x in P.reshape(12)]
    return info

