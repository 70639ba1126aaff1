"""Two-view triangulation for tracking's map extension: rays from pixels, midpoints of two rays."""

from __future__ import annotations

import numpy as np


def rays(K_inv: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Camera-frame directions (N, 3) of pixels (N, 2): K⁻¹ [u, v, 1] (not normalised)."""
    return np.column_stack([uv, np.ones(len(uv))]) @ K_inv.T


def midpoints(origin_a: np.ndarray, ray_a: np.ndarray, origin_b: np.ndarray, ray_b: np.ndarray) -> np.ndarray:
    """Midpoints of the shortest segments between rays a and b (N each)."""
    w0 = origin_a - origin_b
    a, b, c = np.sum(ray_a * ray_a, 1), np.sum(ray_a * ray_b, 1), np.sum(ray_b * ray_b, 1)
    d, e = np.sum(ray_a * w0, 1), np.sum(ray_b * w0, 1)
    denom = np.maximum(a * c - b * b, 1e-12)
    s, t = (b * e - c * d) / denom, (a * e - b * d) / denom
    return 0.5 * ((origin_a + s[:, None] * ray_a) + (origin_b + t[:, None] * ray_b))
