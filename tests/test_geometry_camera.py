"""The pinhole back-projection: a round trip through the projection, broadcasting, and the official bits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.geometry import camera
from vista_edge.pointcloud import backproject, thinned_points

seeds = st.integers(min_value=0, max_value=2**31 - 1)


def random_K(rng: np.random.Generator) -> np.ndarray:
    fx, fy = rng.uniform(50.0, 400.0, 2)
    return np.array([[fx, 0.0, rng.uniform(80, 140)], [0.0, fy, rng.uniform(80, 140)], [0.0, 0.0, 1.0]])


@settings(max_examples=40, deadline=None)
@given(seed=seeds)
def test_backprojected_points_project_back_to_their_pixels(seed):
    rng = np.random.default_rng(seed)
    K = random_K(rng)
    u, v = rng.uniform(0, 224, (2, 3, 50))
    z = rng.uniform(0.1, 20.0, (3, 50)).astype(np.float32)
    points = camera.backproject(u, v, z, K)
    assert points.shape == (3, 50, 3) and points.dtype == np.float64
    projected = points @ K.T
    np.testing.assert_allclose(projected[..., :2] / projected[..., 2:], np.stack([u, v], axis=-1), atol=1e-9)
    np.testing.assert_array_equal(points[..., 2], z)


def test_one_depth_for_many_pixels_broadcasts():
    K = random_K(np.random.default_rng(0))
    uv = np.array([[10.0, 20.0], [100.0, 5.0]])
    points = camera.backproject(uv[:, 0], uv[:, 1], 2.5, K)
    np.testing.assert_array_equal(points, camera.backproject(uv[:, 0], uv[:, 1], np.full(2, 2.5), K))


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_depth_maps_keep_the_official_bits(seed):
    """K⁻¹ [u, v, 1] z as the official compute_local_pointclouds writes it, integer pixels, float32 depth."""
    rng = np.random.default_rng(seed)
    K = random_K(rng).astype(rng.choice([np.float32, np.float64]))
    depth = rng.uniform(0.1, 5.0, (12, 16)).astype(np.float32)
    u, v = np.meshgrid(np.arange(16, dtype=np.float64), np.arange(12, dtype=np.float64))
    x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    np.testing.assert_array_equal(backproject(depth, K), np.stack([x * depth, y * depth, depth], axis=-1))


def test_thinned_points_keep_confident_valid_pixels_on_the_grid():
    rng = np.random.default_rng(1)
    K = random_K(rng)
    depth = rng.uniform(0.5, 3.0, (8, 8)).astype(np.float32)
    depth[0, 0], depth[0, 2] = np.nan, -1.0
    conf = np.full((8, 8), 5.0, np.float32)
    conf[2, 2] = 1.0
    grey = np.arange(64, dtype=np.uint8).reshape(8, 8)
    points, rgb = thinned_points(depth, conf, K, grey, conf_thres=2.0, step=2)
    assert len(points) == 16 - 3 and rgb.shape == (13, 3) and rgb.dtype == np.uint8
    full = backproject(depth, K)
    rows, cols = np.nonzero(np.isin(full[..., 2], points[:, 2]))
    np.testing.assert_array_equal(points, full[rows, cols])
    np.testing.assert_array_equal(rgb[:, 0], grey[rows, cols])


@settings(max_examples=40, deadline=None)
@given(seed=seeds)
def test_rays_are_unit_depth_back_projections_in_the_trackers_bits(seed):
    rng = np.random.default_rng(seed)
    K = random_K(rng)
    uv = rng.uniform(0, 640, (30, 2)).astype(rng.choice([np.float32, np.float64]))
    rays = camera.rays(uv, K)
    np.testing.assert_array_equal(rays, np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(K).T)
    np.testing.assert_allclose(rays, camera.backproject(uv[:, 0], uv[:, 1], 1.0, K), rtol=0, atol=1e-13)
    assert camera.rays(uv.reshape(5, 6, 2), K).shape == (5, 6, 3)


def test_rays_read_the_skew():
    K = np.array([[200.0, 5.0, 100.0], [0.0, 210.0, 90.0], [0.0, 0.0, 1.0]])
    uv = np.array([[150.0, 40.0], [3.0, 200.0]])
    np.testing.assert_allclose(camera.rays(uv, K) @ K.T, np.column_stack([uv, np.ones(2)]), atol=1e-12)
