"""Shared-intrinsics fit: exact recovery on synthetic pinhole pointmaps, official value on the fixture."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TINY_A
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.intrinsics import estimate_shared_intrinsics

SIZE = 224


def _pinhole_points(fx: float, fy: float, depth: np.ndarray) -> np.ndarray:
    """Back-project integer pixel indices with principal point (112, 112), as the fit assumes."""
    rows, cols = np.meshgrid(np.arange(SIZE), np.arange(SIZE), indexing="ij")
    x = (cols - SIZE / 2) / fx * depth
    y = (rows - SIZE / 2) / fy * depth
    return np.stack([x, y, depth], axis=-1).astype(np.float64)


@settings(max_examples=25, deadline=None)
@given(fx=st.floats(50.0, 800.0), fy=st.floats(50.0, 800.0), seed=st.integers(0, 2**31))
def test_recovers_focal_lengths_of_a_pinhole_camera(fx: float, fy: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    depth_i, depth_j = rng.uniform(0.5, 10.0, (2, SIZE, SIZE))
    conf_i, conf_j = rng.uniform(1.0, 20.0, (2, SIZE, SIZE))
    K = estimate_shared_intrinsics(_pinhole_points(fx, fy, depth_i), conf_i, _pinhole_points(fx, fy, depth_j), conf_j)
    np.testing.assert_allclose(K, [[fx, 0, 112], [0, fy, 112], [0, 0, 1]], rtol=1e-9)


def test_non_finite_ratios_count_as_zero() -> None:
    points = _pinhole_points(300.0, 200.0, np.full((SIZE, SIZE), 2.0))
    broken = points.copy()
    broken[:10, :, 2] = 0.0  # X/Z = +-inf or NaN there: dropped from both sums
    conf = np.ones((SIZE, SIZE))
    K = estimate_shared_intrinsics(broken, conf, points, conf)
    assert np.isfinite(K).all()
    np.testing.assert_allclose(K[0, 0], 300.0, rtol=1e-9)


def test_confidence_weights_the_fit() -> None:
    points_i = _pinhole_points(100.0, 100.0, np.full((SIZE, SIZE), 3.0))
    points_j = _pinhole_points(400.0, 400.0, np.full((SIZE, SIZE), 3.0))
    low, high = np.full((SIZE, SIZE), 1e-9), np.full((SIZE, SIZE), 50.0)
    K = estimate_shared_intrinsics(points_i, high, points_j, low)
    assert abs(K[0, 0] - 100.0) < 1e-3  # conf floored at 1e-6, so view j barely counts


def test_matches_official_on_fixture() -> None:
    out = np.load(TINY_A / "outputs.npz")
    K = estimate_shared_intrinsics(out["pts3d_i"], out["conf_i"], out["pts3d_j"], out["conf_j"])
    assert np.abs(K - out["K_shared"]).max() / np.abs(out["K_shared"]).max() <= 1e-4


def test_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="pts3d_j"):
        estimate_shared_intrinsics(np.ones((4, 4, 3)), np.ones((4, 4)), np.ones((5, 4, 3)), np.ones((4, 4)))
