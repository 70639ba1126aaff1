"""The pinhole camera: pixels and depth -> points in the camera frame, x right, y down, z forward.

Two forms, each kept to the bit of what its users were validated with:
- `backproject`: the network's depth maps, per axis as the official code writes it
  (K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], skew not read; pixel (u, v) = (column, row)).
- `rays`: the tracker's bearing rays K⁻¹ [u, v, 1] for any pinhole K (a skew included), which
  it scales by depth itself. On `backproject` the tracker's poses change beyond rounding (the
  ATE of `benchmarks/tracking_latency.py` moves in its third decimal), so it keeps its form.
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


def rays(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Bearing rays (..., 3) = K⁻¹ [u, v, 1] of pixels uv (..., 2), z = 1: points at depth d are rays · d."""
    uv = np.asarray(uv)
    homogeneous = np.concatenate([uv, np.ones((*uv.shape[:-1], 1))], axis=-1)
    return homogeneous @ np.linalg.inv(K).T
