"""One pinhole K shared by the two views of a pair, fitted to their pointmaps (OFFICIAL_FACTS §3.4).

The official pipeline fixes the principal point at (W/2, H/2) = (112, 112) and solves
each focal length in closed form by confidence-weighted least squares over every pixel of
both views: u ~ fx * X/Z, v ~ fy * Y/Z, with integer pixel indices u = col - cx, v = row - cy.

It runs about once per keyframe (for the pass of each view's best node), on the pipeline's
hot path: the sums run in the inputs' precision (float32 network outputs stay float32, about
1e-7 relative from the float64 sums) as a few BLAS dot products. A non-finite ratio (Z = 0)
makes a sum non-finite; only then are the ratios masked, in float64.
"""

from __future__ import annotations

import numpy as np

CONF_FLOOR = 1e-6


def _check(name: str, array: np.ndarray, shape: tuple[int, ...]) -> None:
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")


def estimate_shared_intrinsics(
    pts3d_i: np.ndarray, conf_i: np.ndarray, pts3d_j: np.ndarray, conf_j: np.ndarray
) -> np.ndarray:
    """(H, W, 3) pointmaps and (H, W) confidences of both views -> K (3, 3) float64.

    fx = sum(w a u) / sum(w a^2), fy = sum(w b v) / sum(w b^2), a = X/Z, b = Y/Z (non-finite -> 0),
    w = max(conf, 1e-6); cx = W/2, cy = H/2.
    """
    height, width = conf_i.shape
    for name, array, shape in (
        ("pts3d_i", pts3d_i, (height, width, 3)),
        ("pts3d_j", pts3d_j, (height, width, 3)),
        ("conf_j", conf_j, (height, width)),
    ):
        _check(name, array, shape)
    views = ((pts3d_i, conf_i), (pts3d_j, conf_j))
    sums = _focal_sums(views, mask_non_finite=False)
    if not np.isfinite(sums).all():
        exact = tuple((points.astype(np.float64), conf.astype(np.float64)) for points, conf in views)
        sums = _focal_sums(exact, mask_non_finite=True)
    cx, cy = width / 2.0, height / 2.0
    fx = sums[0] / sums[1]
    fy = sums[2] / sums[3]
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _focal_sums(views: tuple[tuple[np.ndarray, np.ndarray], ...], *, mask_non_finite: bool) -> np.ndarray:
    """[sum(w a u), sum(w a^2), sum(w b v), sum(w b^2)] over both views, in the inputs' precision."""
    dtype = np.result_type(*(array for view in views for array in view), np.float32)
    height, width = views[0][1].shape
    u = np.arange(width, dtype=dtype) - dtype.type(width / 2.0)
    v = np.arange(height, dtype=dtype) - dtype.type(height / 2.0)
    one, floor = dtype.type(1.0), dtype.type(CONF_FLOOR)
    sums = np.zeros(4)
    for points, conf in views:
        # network confidences are >= 1: the floored copy is made only when the floor changes a weight
        weights = conf if conf.min() >= floor else np.maximum(conf, floor)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inverse_z = np.divide(one, points[..., 2])
            a = np.multiply(points[..., 0], inverse_z)
            b = np.multiply(points[..., 1], inverse_z, out=inverse_z)
            if mask_non_finite:
                a[~np.isfinite(a)] = 0.0
                b[~np.isfinite(b)] = 0.0
            weighted = np.multiply(weights, a)
            sum_au, sum_aa = float((weighted @ u).sum()), float(np.vdot(weighted, a))
            weighted = np.multiply(weights, b, out=weighted)
            sums += (sum_au, sum_aa, float((v @ weighted).sum()), float(np.vdot(weighted, b)))
        del weights, inverse_z, a, b, weighted  # free before the next view allocates
    return sums
