"""ROS image messages to RGB: `sensor_msgs/Image` in the common encodings and `sensor_msgs/CompressedImage`.

Pure NumPy / OpenCV on deserialised messages (any object with the message's fields), so the
decoding is tested without a bag. Bayer names follow ROS (`bayer_rggb8`: the top-left 2x2 block
is R G / G B); OpenCV names the same patterns by the second row's pixels, so the table maps
them as cv_bridge does.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (IMAGE, COMPRESSED)

_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
}
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3, **dict.fromkeys(_BAYER, 1)}
SUPPORTED_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", *_BAYER)


class ImageDecodeError(ValueError):
    """A message this module cannot turn into RGB; the text names what it got and what works."""


def stamp_ns(message: Any) -> int:
    """A message's header stamp in integer nanoseconds (ROS 1 `secs`/`nsecs` arrive as `sec`/`nanosec`)."""
    stamp = message.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def check_encoding(message: Any, msgtype: str) -> None:
    """ImageDecodeError for an encoding or format that `to_rgb` does not take (checked before a run starts)."""
    if msgtype == IMAGE and message.encoding.lower() not in _CHANNELS:
        raise ImageDecodeError(
            f"image encoding {message.encoding!r} is not supported: record {', '.join(SUPPORTED_ENCODINGS)} "
            "or sensor_msgs/CompressedImage (jpeg, png)"
        )
    if msgtype == COMPRESSED and "compresseddepth" in message.format.lower().replace(" ", ""):
        raise ImageDecodeError(
            f"compressed format {message.format!r} is a depth image: give the colour or grey image topic"
        )


def to_rgb(message: Any, msgtype: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an Image or CompressedImage message (grey replicated to 3 channels)."""
    check_encoding(message, msgtype)
    if msgtype == COMPRESSED:
        bgr = cv2.imdecode(np.frombuffer(bytes(message.data), dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ImageDecodeError(f"a {message.format!r} compressed image cannot be decoded: record jpeg or png")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return _raw_rgb(message)


def _raw_rgb(message: Any) -> np.ndarray:
    encoding = message.encoding.lower()
    channels = _CHANNELS[encoding]
    height, width, step = int(message.height), int(message.width), int(message.step)
    data = np.asarray(message.data, dtype=np.uint8)
    if step < width * channels or data.size < height * step or height == 0 or width == 0:
        raise ImageDecodeError(
            f"a {width}x{height} {encoding} image holds {data.size} bytes with step {step}: the message is "
            "malformed (expected step >= width x channels and height x step bytes)"
        )
    rows = data[: height * step].reshape(height, step)[:, : width * channels]
    pixels = rows.reshape(height, width, channels)
    if encoding in _BAYER:
        return cv2.cvtColor(pixels[:, :, 0], _BAYER[encoding])
    if channels == 1:
        return np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr") or encoding == "8uc3":  # 8UC3 is OpenCV's own order, BGR
        return np.ascontiguousarray(pixels[:, :, 2::-1])
    return np.ascontiguousarray(pixels[:, :, :3])
