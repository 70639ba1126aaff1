"""Preprocessing reproduces the official loader on fixture A, pixel for pixel."""

import numpy as np
import pytest
from conftest import TINY_A
from PIL import Image

from vista_edge.errors import InputError
from vista_edge.preprocess import GREY_WEIGHTS, crop_resize, grey, normalize


def _rgb(path):
    return np.asarray(Image.open(path).convert("RGB"))


@pytest.mark.parametrize(("source", "view", "key"), [("source1", "image1", "i"), ("source2", "image2", "j")])
def test_matches_official_fixture(source, view, key):
    inputs = np.load(TINY_A / "inputs.npz")
    cropped = crop_resize(_rgb(TINY_A / f"{source}_640x480.png"))
    np.testing.assert_array_equal(cropped, _rgb(TINY_A / f"{view}.png"))
    np.testing.assert_array_equal(normalize(cropped), inputs[f"img_{key}"])
    np.testing.assert_array_equal(grey(cropped), inputs[f"gray_{key}"])


def test_portrait_and_small_inputs():
    portrait = np.zeros((500, 300, 3), np.uint8)
    assert crop_resize(portrait).shape == (224, 224, 3)
    with pytest.raises(InputError, match="too small"):
        crop_resize(np.zeros((20, 30, 3), np.uint8))
    with pytest.raises(InputError, match="uint8 RGB"):
        crop_resize(np.zeros((100, 100), np.uint8))
    with pytest.raises(InputError, match="crop_resize"):
        normalize(np.zeros((100, 100, 3), np.uint8))


def test_grey_is_the_official_float32_sum_on_every_colour():
    levels = np.arange(256, dtype=np.uint8)
    for red in range(0, 256, 32):  # 2^24 colours, 2^21 at a time
        colours = np.stack(np.meshgrid(levels[red : red + 32], levels, levels, indexing="ij"), -1).reshape(-1, 256, 3)
        r, g, b = np.moveaxis(colours.astype(np.float32) / np.float32(255.0), -1, 0)
        official = (GREY_WEIGHTS[0] * r + GREY_WEIGHTS[1] * g + GREY_WEIGHTS[2] * b) * np.float32(255.0)
        np.testing.assert_array_equal(grey(colours), official.astype(np.uint8))
