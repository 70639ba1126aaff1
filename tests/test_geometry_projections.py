"""Sim(3) splitting and snapping, SO(3) projection and angle: properties on random groups elements,
and the bits of the copies they replaced (the pose head's SVD, the graph's nearest similarity)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_geometry_groups import BATCH_SHAPES, KINDS, assert_close, sample_tangent

from vista_edge.geometry import sim3, so3
from vista_edge.pose_head import ROW_NORM_EPS, rotation_from_rot9

seeds = st.integers(min_value=0, max_value=2**31 - 1)


def assert_rotations(R: np.ndarray, atol: float = 1e-12) -> None:
    eye = np.broadcast_to(np.eye(3), R.shape)
    assert_close(R @ np.swapaxes(R, -1, -2), eye, atol=atol)
    assert_close(np.linalg.det(R), np.ones(R.shape[:-2]), atol=atol)


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_split_recomposes_random_similarities(shape, kind, seed):
    rng = np.random.default_rng(seed)
    T = sim3.exp(sample_tangent(sim3, shape, kind, rng))
    pose, s = sim3.split(T)
    assert pose.shape == T.shape and np.shape(s) == shape
    assert_rotations(pose[..., :3, :3])
    assert_close(pose[..., :3, 3], T[..., :3, 3], atol=0)
    assert_close(
        sim3.from_rotation_translation_scale(pose[..., :3, :3], pose[..., :3, 3], s), T, atol=1e-12 * np.abs(T).max()
    )
    assert_close(s, sim3.scale(T), atol=0)
    assert_close(pose[..., :3, :3], sim3.rotation(T), atol=0)


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_nearest_snaps_drifted_similarities_back(shape, seed):
    rng = np.random.default_rng(seed)
    T = sim3.exp(sample_tangent(sim3, shape, "far_scale", rng))
    assert_close(sim3.nearest(T), T, atol=1e-12 * np.abs(T).max())  # on the group already: unchanged
    drifted = T.copy()
    drifted[..., :3, :3] += 1e-4 * np.abs(T[..., :3, :3]).max() * rng.standard_normal((*shape, 3, 3))
    drifted[..., 3, :3] = 1e-6
    snapped = sim3.nearest(drifted)
    assert_rotations(sim3.rotation(snapped))
    assert_close(snapped[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (*shape, 4)), atol=0)
    assert_close(snapped[..., :3, 3], drifted[..., :3, 3], atol=0)
    assert_close(sim3.nearest(snapped), snapped, atol=1e-12 * np.abs(T).max())  # idempotent
    assert_close(snapped, T, atol=1e-3 * np.abs(T).max())


@settings(max_examples=50, deadline=None)
@given(seed=seeds)
def test_nearest_and_from_scale_keep_the_bits_of_the_graph_code(seed):
    """The view graph snapped nodes with SVD(sR) -> mean(σ)·UVᵀ and built scale edges with np.diag."""
    rng = np.random.default_rng(seed)
    M = sim3.exp(sample_tangent(sim3, (), "generic", rng)) + np.pad(
        1e-5 * rng.standard_normal((3, 3)), ((0, 1), (0, 1))
    )
    u, singular, vt = np.linalg.svd(M[:3, :3])
    expected = M.copy()
    expected[:3, :3] = float(np.mean(singular)) * (u @ vt)
    expected[3] = (0.0, 0.0, 0.0, 1.0)
    np.testing.assert_array_equal(sim3.nearest(M), expected)
    s = float(np.exp(rng.uniform(-3, 3)))
    np.testing.assert_array_equal(sim3.from_scale(s), np.diag([s, s, s, 1.0]))
    assert sim3.from_scale(np.full((2, 3), s)).shape == (2, 3, 4, 4)


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_project_is_the_nearest_proper_rotation(shape, seed):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((*shape, 3, 3))
    R = so3.project(M)
    assert_rotations(R)
    assert_close(so3.project(R), R, atol=1e-12)
    others = so3.exp(rng.standard_normal((8, *shape, 3)))  # no other rotation is nearer to M
    assert np.all(np.linalg.norm(M - R, axis=(-2, -1)) <= np.linalg.norm(M - others, axis=(-2, -1)) + 1e-12)
    rotation, signed = so3.polar(M)
    assert_close(rotation, R, atol=0)
    assert_close(signed.sum(axis=-1), np.trace(np.swapaxes(R, -1, -2) @ M, axis1=-2, axis2=-1), atol=1e-12)


def test_project_fixes_a_reflection():
    reflection = np.diag([1.0, 1.0, -1.0]) @ so3.exp([0.3, -0.2, 0.1])
    R, signed = so3.polar(reflection)
    assert_rotations(R)
    assert signed[-1] < 0 and np.linalg.det(R) == pytest.approx(1.0)


@settings(max_examples=50, deadline=None)
@given(seed=seeds)
def test_project_keeps_the_bits_of_the_pose_head(seed):
    """The official pose head's recipe, R = V diag(1, 1, det(VUᵀ)) Uᵀ of SVD(Mnᵀ), is project(Mnᵀ)ᵀ."""
    rng = np.random.default_rng(seed)
    rot9 = rng.standard_normal((4, 9)).astype(rng.choice([np.float32, np.float64]))
    matrix = rot9.astype(np.float64).reshape(4, 3, 3)
    normalised = matrix / np.maximum(np.linalg.norm(matrix, axis=-1, keepdims=True), ROW_NORM_EPS)
    u, _, vt = np.linalg.svd(np.swapaxes(normalised, -1, -2))
    v, ut = np.swapaxes(vt, -1, -2), np.swapaxes(u, -1, -2)
    det = np.linalg.det(v @ ut)
    fix = np.ones((*det.shape, 3))
    fix[..., 2] = np.sign(det) + (det == 0)
    np.testing.assert_array_equal(rotation_from_rot9(rot9), (v * fix[..., None, :]) @ ut)


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_angle_is_the_norm_of_the_tangent(kind, seed):
    rng = np.random.default_rng(seed)
    phi = sample_tangent(so3, (6,), kind, rng)
    assert_close(so3.angle(so3.exp(phi)), np.linalg.norm(phi, axis=-1), atol=1e-9 if kind == "near_pi" else 1e-12)


def test_angle_is_accurate_near_zero():
    phi = np.array([1e-9, -2e-9, 0.5e-9])
    assert so3.angle(so3.exp(phi)) == pytest.approx(np.linalg.norm(phi), rel=1e-6)
    assert so3.angle(np.eye(3)) == 0.0
