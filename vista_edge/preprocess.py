"""Image preprocessing exactly as the official images-only loader does it (OFFICIAL_FACTS §1).

The resize must be PIL's Lanczos: OpenCV's Lanczos kernel has no antialiasing and gives
different pixels, which the network would see as a different image.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

from vista_edge.errors import InputError
from vista_edge.frontend import IMAGE_SIZE

EDGE_TRIM = 10
# Torchvision's grayscale weights on [0, 1] RGB, truncated to uint8 by run.py.
GREY_WEIGHTS = np.array([0.2989, 0.587, 0.114], dtype=np.float32)
# Per channel, weight * (level / 255) in float32 for every uint8 level: the exact terms `grey` sums.
_GREY_TERMS = GREY_WEIGHTS[:, None] * (np.arange(256, dtype=np.float32) / np.float32(255.0))
# The float32 partial sum red term + green term for every (r, g), at index r + 256 g: a pixel's
# first two bytes read as one little-endian uint16.
_RED_GREEN_SUMS = (_GREY_TERMS[0][None, :] + _GREY_TERMS[1][:, None]).ravel()


def crop_resize(rgb_u8: np.ndarray) -> np.ndarray:
    """Any (H, W, 3) uint8 RGB image -> the (224, 224, 3) uint8 network view.

    Trim 10 px per side, Lanczos-resize to cover 224 x 224 keeping the aspect, then a
    centre crop whose offset is rounded half to even (numpy), as the official code.
    """
    if rgb_u8.ndim != 3 or rgb_u8.shape[2] != 3 or rgb_u8.dtype != np.uint8:
        raise InputError(f"expected an (H, W, 3) uint8 RGB image, got {rgb_u8.shape} {rgb_u8.dtype}")
    height, width = rgb_u8.shape[:2]
    if width <= 2 * EDGE_TRIM or height <= 2 * EDGE_TRIM:
        raise InputError(f"image {width}x{height} is too small: it needs more than {2 * EDGE_TRIM} px per side")
    # one copy of the trimmed pixels (fromarray of the full frame, then crop, copies twice)
    trimmed = np.ascontiguousarray(rgb_u8[EDGE_TRIM : height - EDGE_TRIM, EDGE_TRIM : width - EDGE_TRIM])
    image = Image.fromarray(trimmed)
    trimmed_w, trimmed_h = image.size
    scale = max(IMAGE_SIZE / trimmed_w, IMAGE_SIZE / trimmed_h) + 1e-8
    new_w, new_h = int(trimmed_w * scale), int(trimmed_h * scale)
    image = image.resize((new_w, new_h), Image.LANCZOS)
    half = IMAGE_SIZE / 2
    left, top = int(np.round(new_w / 2 - half)), int(np.round(new_h / 2 - half))
    return np.asarray(image.crop((left, top, left + IMAGE_SIZE, top + IMAGE_SIZE)))


def normalize(view_u8: np.ndarray) -> np.ndarray:
    """(224, 224, 3) uint8 RGB -> (1, 3, 224, 224) float32 in [-1, 1], the encoder's input."""
    if view_u8.shape != (IMAGE_SIZE, IMAGE_SIZE, 3) or view_u8.dtype != np.uint8:
        raise InputError(
            f"expected a preprocessed ({IMAGE_SIZE}, {IMAGE_SIZE}, 3) uint8 RGB view, got "
            f"{view_u8.shape} {view_u8.dtype}: run vista_edge.preprocess.crop_resize first"
        )
    scaled = view_u8.astype(np.float32) / np.float32(255.0)
    return ((scaled - np.float32(0.5)) / np.float32(0.5)).transpose(2, 0, 1)[None].copy()


def grey(view_u8: np.ndarray) -> np.ndarray:
    """The uint8 grey image the official code feeds to keyframe flow and loop detection.

    The official sums w_r r + w_g g + w_b b left to right in float32 on [0, 1] values (a dot
    product rounds differently). The same float32 terms and partial sums are looked up: r + g
    from a 65536-entry table indexed by each pixel's (r, g) bytes, then b's term is added: the
    same arithmetic (checked on all 2^24 colours) in two passes over the image fewer.
    """
    if view_u8.dtype != np.uint8 or view_u8.ndim != 3 or view_u8.shape[2] != 3:
        raise InputError(f"expected an (H, W, 3) uint8 RGB view, got {view_u8.shape} {view_u8.dtype}")
    flat = np.ascontiguousarray(view_u8).reshape(-1)
    red_green = np.ndarray((flat.size // 3,), dtype="<u2", buffer=flat, strides=(3,))
    luminance = np.take(_RED_GREEN_SUMS, red_green)
    luminance += np.take(_GREY_TERMS[2], flat[2::3])
    luminance *= np.float32(255.0)
    return luminance.astype(np.uint8).reshape(view_u8.shape[:2])
