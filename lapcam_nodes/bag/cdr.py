"""Deterministic CDR for the three message types a recording of the camera holds.

Why not rclpy.serialization.serialize_message: it leaves the alignment padding bytes
uninitialised (they differ from run to run), so two bags of the same content would
differ byte-wise. Here the encoding is little-endian CDR (XCDR1) with zeroed padding, so
the procedure generator (sim.procedures) writes byte-identical bags for a seed;
tests/test_procedures.py checks that rclpy deserialises these to the same messages.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


class _Cdr:
    """Append-only CDR_LE buffer; alignment counts from after the 4-byte encapsulation header."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")   # CDR_LE encapsulation

    def _align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf += int(v).to_bytes(4, "little", signed=False)

    def i32(self, v: int) -> None:
        self._align(4)
        self.buf += int(v).to_bytes(4, "little", signed=True)

    def u8(self, v: int) -> None:
        self.buf.append(int(v) & 0xFF)

    def string(self, s: str) -> None:
        b = s.encode("utf-8") + b"\x00"
        self.u32(len(b))
        self.buf += b

    def f64_seq(self, vals: Sequence[float], fixed: bool = False) -> None:
        if not fixed:
            self.u32(len(vals))
        if len(vals):
            self._align(8)
            self.buf += np.asarray(vals, "<f8").tobytes()

    def header(self, t_ns: int, frame_id: str) -> None:
        self.i32(t_ns // 1_000_000_000)
        self.u32(t_ns % 1_000_000_000)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def cdr_joint_state(t_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float]) -> bytes:
    """sensor_msgs/msg/JointState with an empty frame id and no effort."""
    c = _Cdr()
    c.header(t_ns, "")
    c.u32(len(names))
    for n in names:
        c.string(n)
    c.f64_seq(position)
    c.f64_seq(velocity)
    c.f64_seq([])
    return c.bytes()


def cdr_image_rgb8(t_ns: int, frame_id: str, rgb: np.ndarray) -> bytes:
    """sensor_msgs/msg/Image, rgb8, little-endian, rows packed (step = 3 x width)."""
    h, w = rgb.shape[:2]
    c = _Cdr()
    c.header(t_ns, frame_id)
    c.u32(h)
    c.u32(w)
    c.string("rgb8")
    c.u8(0)
    c.u32(3 * w)
    data = np.ascontiguousarray(rgb, np.uint8).tobytes()
    c.u32(len(data))
    c.buf += data
    return c.bytes()


def cdr_camera_info(t_ns: int, frame_id: str, K: np.ndarray, width: int, height: int) -> bytes:
    """sensor_msgs/msg/CameraInfo of a distortion-free pinhole: plumb_bob, R = I, P = [K | 0], no ROI."""
    K = np.asarray(K, float).reshape(3, 3)
    P = np.zeros((3, 4))
    P[:, :3] = K
    c = _Cdr()
    c.header(t_ns, frame_id)
    c.u32(height)
    c.u32(width)
    c.string("plumb_bob")
    c.f64_seq([0.0] * 5)
    c.f64_seq(K.reshape(9), fixed=True)
    c.f64_seq(np.eye(3).reshape(9), fixed=True)
    c.f64_seq(P.reshape(12), fixed=True)
    c.u32(0)
    c.u32(0)
    for _ in range(4):   # roi: x_offset, y_offset, height, width
        c.u32(0)
    c.u8(0)              # do_rectify
    return c.bytes()
