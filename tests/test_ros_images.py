"""ROS image messages to RGB: every supported encoding, compressed images, and the refusals."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from runtime.sources.ros_images import COMPRESSED, IMAGE, ImageDecodeError, stamp_ns, to_rgb

RNG = np.random.default_rng(4)
RGB = RNG.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)


def image(pixels: np.ndarray, encoding: str, pad: int = 0) -> SimpleNamespace:
    """An Image-like message; `pad` bytes of row padding (step > width x channels)."""
    rows = pixels.reshape(pixels.shape[0], -1)
    padded = np.concatenate([rows, np.full((rows.shape[0], pad), 7, np.uint8)], axis=1)
    return SimpleNamespace(
        encoding=encoding, height=pixels.shape[0], width=pixels.shape[1], step=padded.shape[1], data=padded.ravel()
    )


@pytest.mark.parametrize("pad", [0, 3])
def test_raw_encodings_give_the_same_rgb(pad: int) -> None:
    assert np.array_equal(to_rgb(image(RGB, "rgb8", pad), IMAGE), RGB)
    assert np.array_equal(to_rgb(image(RGB[:, :, ::-1].copy(), "bgr8", pad), IMAGE), RGB)
    rgba = np.concatenate([RGB, np.full((6, 8, 1), 255, np.uint8)], axis=2)
    assert np.array_equal(to_rgb(image(rgba, "rgba8", pad), IMAGE), RGB)
    assert np.array_equal(to_rgb(image(rgba[:, :, [2, 1, 0, 3]].copy(), "bgra8", pad), IMAGE), RGB)


def test_mono8_is_replicated_to_three_channels() -> None:
    grey = RGB[:, :, 0].copy()
    out = to_rgb(image(grey[:, :, None], "mono8"), IMAGE)
    assert out.shape == (6, 8, 3) and all(np.array_equal(out[:, :, k], grey) for k in range(3))


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_demosaic_to_the_recorded_colour(pattern: str) -> None:
    """A flat colour mosaiced in the ROS pattern decodes back to that colour (away from the border)."""
    colour = np.array([200, 90, 30], np.uint8)
    flat = np.broadcast_to(colour, (16, 16, 3))
    channel = {"r": 0, "g": 1, "b": 2}
    mosaic = np.empty((16, 16), np.uint8)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        mosaic[dy::2, dx::2] = flat[dy::2, dx::2, channel[pattern[k]]]
    out = to_rgb(image(mosaic[:, :, None], f"bayer_{pattern}8"), IMAGE)
    assert np.array_equal(out[2:-2, 2:-2], np.broadcast_to(colour, (12, 12, 3)))


@pytest.mark.parametrize("extension", [".jpg", ".png"])
def test_compressed_images_decode_as_opencv_reads_the_file(extension: str, tmp_path) -> None:
    path = tmp_path / f"frame{extension}"
    cv2.imwrite(str(path), cv2.cvtColor(RGB, cv2.COLOR_RGB2BGR))
    message = SimpleNamespace(format=extension[1:], data=np.frombuffer(path.read_bytes(), np.uint8))
    expected = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(to_rgb(message, COMPRESSED), expected)


@pytest.mark.parametrize(
    ("message", "msgtype", "fragment"),
    [
        (SimpleNamespace(encoding="16UC1", height=2, width=2, step=4, data=np.zeros(8, np.uint8)), IMAGE, "16UC1"),
        (SimpleNamespace(encoding="rgb8", height=4, width=4, step=12, data=np.zeros(20, np.uint8)), IMAGE, "malformed"),
        (SimpleNamespace(format="16UC1; compressedDepth", data=np.zeros(9, np.uint8)), COMPRESSED, "depth image"),
        (SimpleNamespace(format="jpeg", data=np.zeros(9, np.uint8)), COMPRESSED, "cannot be decoded"),
    ],
)
def test_unusable_images_are_one_line_errors(message, msgtype: str, fragment: str) -> None:
    with pytest.raises(ImageDecodeError, match=fragment) as caught:
        to_rgb(message, msgtype)
    assert "\n" not in str(caught.value)


def test_header_stamps_are_integer_nanoseconds() -> None:
    message = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=1_700_000_000, nanosec=33_333_333)))
    assert stamp_ns(message) == 1_700_000_000_033_333_333
