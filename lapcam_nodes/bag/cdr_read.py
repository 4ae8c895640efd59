"""Direct CDR reading of the two message types the event parser reads per frame (the
writing side, for the bags the simulator records, is ``cdr.py``).

Why: rclpy's deserialize builds a full message object for every image (its pixel
array copied into an ``array.array``, then copied again into NumPy) and for every
joint state (100 Hz: several per frame); on the 15 fps bags that was about a tenth
of the parse time.  Here a little-endian CDR (XCDR1) payload of
``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/JointState`` is read with ``struct``
and the pixels are a NumPy view of the record (no copy until the RGB frame is made).

Only the fields the parser uses are read.  ``parse.iter_bag_frames`` checks the first
message of each channel against the bag reader's own decoder (rclpy or the embedded
schema) and uses the generic decoder for the whole channel when anything differs, or
for any payload this reader does not accept (big-endian, cut short): the values are
the ones the generic decoder gives, or the generic decoder's error is raised.
"""
from __future__ import annotations

import struct
from types import SimpleNamespace
from typing import Any

import numpy as np

__all__ = ["read_image", "read_joint_state", "FAST_READERS", "same_fields"]

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_HW = struct.Struct("<II")


def _payload(data: Any) -> memoryview:
    buf = memoryview(data)
    if len(buf) < 12 or buf[0] != 0 or buf[1] != 1:      # CDR_LE encapsulation only
        raise ValueError("not a little-endian CDR payload")
    return buf[4:]


def _string(b: memoryview, pos: int) -> tuple[str, int]:
    pos = (pos + 3) & ~3
    (n,) = _U32.unpack_from(b, pos)
    pos += 4
    if n == 0 or pos + n > len(b) or b[pos + n - 1] != 0:
        raise ValueError("bad string")
    return bytes(b[pos:pos + n - 1]).decode("utf-8"), pos + n


def _header(b: memoryview) -> tuple[SimpleNamespace, int]:
    sec, nsec = _STAMP.unpack_from(b, 0)
    frame_id, pos = _string(b, 8)
    return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nsec), frame_id=frame_id), pos


def read_image(data: Any) -> SimpleNamespace:
    """sensor_msgs/msg/Image fields (``data``: uint8 array viewing the payload)."""
    b = _payload(data)
    header, pos = _header(b)
    pos = (pos + 3) & ~3
    height, width = _HW.unpack_from(b, pos)
    encoding, pos = _string(b, pos + 8)
    if pos >= len(b):
        raise ValueError("cut short")
    is_bigendian = b[pos]
    pos = (pos + 1 + 3) & ~3
    step, n = _HW.unpack_from(b, pos)
    pos += 8
    if pos + n > len(b):
        raise ValueError("pixel data cut short")
    px = np.frombuffer(b, np.uint8, n, pos)
    return SimpleNamespace(header=header, height=height, width=width, encoding=encoding,
                           is_bigendian=is_bigendian, step=step, data=px)


def read_joint_state(data: Any) -> SimpleNamespace:
    """sensor_msgs/msg/JointState header, names and positions (velocity, effort not read)."""
    b = _payload(data)
    header, pos = _header(b)
    pos = (pos + 3) & ~3
    (k,) = _U32.unpack_from(b, pos)
    pos += 4
    if k > len(b):
        raise ValueError("bad name count")
    names = []
    for _ in range(k):
        s, pos = _string(b, pos)
        names.append(s)
    pos = (pos + 3) & ~3
    (m,) = _U32.unpack_from(b, pos)
    pos += 4
    if m:
        pos = (pos + 7) & ~7
        if pos + 8 * m > len(b):
            raise ValueError("positions cut short")
        position = list(struct.unpack_from(f"<{m}d", b, pos))
    else:
        position = []
    return SimpleNamespace(header=header, name=names, position=position)


FAST_READERS = {"sensor_msgs/msg/Image": read_image, "sensor_msgs/msg/JointState": read_joint_state}


def same_fields(fast: SimpleNamespace, msg: Any) -> bool:
    """The fields read here equal the generic decoder's (checked on a channel's first message)."""
    try:
        if (int(fast.header.stamp.sec), int(fast.header.stamp.nanosec), fast.header.frame_id) != (
                int(msg.header.stamp.sec), int(msg.header.stamp.nanosec), str(msg.header.frame_id)):
            return False
        if hasattr(fast, "position"):
            return list(fast.name) == [str(x) for x in msg.name] and \
                list(fast.position) == [float(x) for x in msg.position]
        gen = np.frombuffer(msg.data if isinstance(msg.data, (bytes, bytearray)) else bytes(msg.data), np.uint8) \
            if not isinstance(msg.data, np.ndarray) else msg.data.view(np.uint8).ravel()
        return ((fast.height, fast.width, fast.encoding, int(fast.is_bigendian), fast.step)
                == (int(msg.height), int(msg.width), str(msg.encoding), int(msg.is_bigendian), int(msg.step))
                and np.array_equal(fast.data, gen))
    except (AttributeError, TypeError, ValueError):
        return False
