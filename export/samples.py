"""Bundled verification images: a procedural textured pair, so export needs no data files.

Two 224x224 RGB views of the same smooth colour field with a few sinusoid textures, the
second shifted and slightly zoomed, so the network sees realistic statistics (smooth
regions, edges, overlap between views) without shipping image files.
"""

from __future__ import annotations

import numpy as np

from vista_edge.frontend import IMAGE_SIZE


def _view(shift: float, zoom: float) -> np.ndarray:
    coords = (np.arange(IMAGE_SIZE, dtype=np.float64) - IMAGE_SIZE / 2) * zoom + IMAGE_SIZE / 2
    y, x = np.meshgrid(coords, coords + shift, indexing="ij")
    r = 0.5 + 0.35 * np.sin(x / 23.0) * np.cos(y / 31.0)
    g = 0.5 + 0.3 * np.cos((x + y) / 17.0) + 0.1 * np.sign(np.sin(x / 9.0))
    b = 0.45 + 0.4 * np.sin(np.hypot(x - 80, y - 140) / 13.0)
    image = np.stack([r, g, b], axis=-1)
    return np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)


def sample_pair() -> tuple[np.ndarray, np.ndarray]:
    """Two (224, 224, 3) uint8 RGB views with overlap: the verification pair."""
    return _view(0.0, 1.0), _view(12.0, 0.94)


def calibration_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    """Other overlapping views of the same field, for int8's activation ranges: calibrating on
    the verification pair itself would make the export check judge int8 on the data it was fitted to."""
    return [(_view(-30.0, 1.08), _view(-18.0, 1.0)), (_view(40.0, 0.9), _view(55.0, 0.86))]
