"""sensor_msgs/Image CDR -> sensor_msgs/CompressedImage CDR, as image_transport's
``compressed`` plugin publishes it (JPEG or PNG, ``format`` "rgb8; jpeg compressed bgr8").

Why: raw images dominate a bag, and zstd does little for them (sizes per minute are in
docs/bags.md); JPEG or PNG is what every ROS tool (rqt, Foxglove, image_transport's
republish) reads back. The CDR side is rosbags
(the image bytes stay a view, nothing is copied before the encoder); the encoder is
OpenCV, which releases the GIL.
"""
from __future__ import annotations

import functools
from typing import Callable

__all__ = ["compressor", "COMPRESSED_TYPE", "FORMATS"]

COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPE = "sensor_msgs/msg/Image"
FORMATS = ("jpeg", "png")


@functools.lru_cache(maxsize=1)
def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def compressor(fmt: str = "jpeg", jpeg_quality: int = 80, png_level: int = 3) -> Callable[[bytes], bytes]:
    """Return ``f(image_cdr) -> compressed_image_cdr``; ``f`` raises ValueError for an
    encoding it cannot compress (rgb8, bgr8, mono8 and their alpha forms are handled).

    Defaults: JPEG quality 80 as image_transport; PNG level 3, not image_transport's 9,
    which costs several times the CPU for slightly smaller files."""
    import cv2
    import numpy as np

    if fmt not in FORMATS:
        raise ValueError(f"compression format must be one of {FORMATS}, not {fmt!r}")
    store = _store()
    Compressed = store.types[COMPRESSED_TYPE]
    ext, params = ((".jpg", [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]) if fmt == "jpeg"
                   else (".png", [cv2.IMWRITE_PNG_COMPRESSION, int(png_level)]))
    to_bgr = {"rgb8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR}
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}

    def compress(data: bytes) -> bytes:
        img = store.deserialize_cdr(data, IMAGE_TYPE)
        enc = img.encoding.lower()
        if enc not in channels:
            raise ValueError(f"cannot compress encoding {img.encoding!r}")
        ch = channels[enc]
        if img.step < img.width * ch or len(img.data) < img.step * img.height:
            raise ValueError(f"image data ({len(img.data)} bytes) does not fit "
                             f"{img.width}x{img.height} {enc} with step {img.step}")
        rows = np.asarray(img.data[:img.step * img.height]).reshape(img.height, img.step)
        pix = rows[:, :img.width * ch].reshape(img.height, img.width, ch)
        if enc in to_bgr:
            pix = cv2.cvtColor(pix, to_bgr[enc])
        ok, buf = cv2.imencode(ext, pix, params)
        if not ok:
            raise ValueError(f"OpenCV could not encode {enc} as {fmt}")
        target = "mono8" if ch == 1 else "bgr8"
        msg = Compressed(header=img.header, format=f"{img.encoding}; {fmt} compressed {target}",
                         data=buf.reshape(-1))
        return bytes(store.serialize_cdr(msg, COMPRESSED_TYPE))

    return compress
