"""The pinhole camera of the network's maps: pixels and depth -> points in the camera frame.

K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; the skew is not read (the network's K has none, nor
has the tracker's). Depth is z; points are x right, y down, z forward (OpenCV). Pixel (u, v) is
(column, row) as the official code indexes them (integer indices, not pixel centres).
"""

from __future__ import annotations

import numpy as np


def backproject(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Points (..., 3) = K⁻¹ [u, v, 1] · z for pixel columns u, rows v and depths z (broadcast).

    Written per axis, ((u - cx) / fx) · z, as the official `compute_local_pointclouds`, so the
    network's point clouds match it to the bit; float64 (K is read as float64).
    """
    K = np.asarray(K, dtype=np.float64)
    x, y = (u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(np.float64, copy=False)
