"""Triangulation geometry: rays through pixels, midpoints of two rays (property tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.live.triangulation import midpoints, rays

coordinate = st.floats(-5.0, 5.0, allow_nan=False)
point = st.tuples(coordinate, coordinate, coordinate)


@settings(max_examples=200, deadline=None)
@given(point, point, point, st.floats(0.1, 10.0))
def test_rays_meeting_at_a_point_give_that_point(target, a, b, length):
    target, a, b = np.array(target), np.array(a), np.array(b)
    ray_a, ray_b = target - a, (target - b) * length
    if np.linalg.norm(ray_a) < 0.1 or np.linalg.norm(ray_b) < 0.1:
        return
    if np.linalg.norm(np.cross(ray_a / np.linalg.norm(ray_a), ray_b / np.linalg.norm(ray_b))) < 0.05:
        return  # near-parallel rays do not fix a point
    found = midpoints(a[None], ray_a[None], b[None], ray_b[None])[0]
    assert np.allclose(found, target, atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(point, st.floats(1.0, 20.0))
def test_skew_rays_give_the_middle_of_their_common_perpendicular(offset, gap):
    """Rays along x at z = 0 and along y at z = gap: the midpoint is (0, 0, gap / 2), shifted with the origins."""
    shift = np.array(offset)
    found = midpoints(
        (np.array([-3.0, 0, 0]) + shift)[None],
        np.array([[1.0, 0, 0]]),
        (np.array([0, 2.0, gap]) + shift)[None],
        np.array([[0, 1.0, 0]]),
    )[0]
    assert np.allclose(found, shift + np.array([0, 0, gap / 2]), atol=1e-9)


def test_rays_invert_the_projection():
    K = np.array([[260.0, 0, 112], [0, 262.0, 110], [0, 0, 1]])
    points = np.random.default_rng(0).uniform([-1, -1, 1], [1, 1, 4], (50, 3))
    uv = (points @ K.T)[:, :2] / points[:, 2:]
    directions = rays(np.linalg.inv(K), uv)
    assert np.allclose(directions * points[:, 2:], points)
