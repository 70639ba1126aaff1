"""Rotation from the raw 9-vector: properties of the row-normalised SVD projection + official values."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TINY_A
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vista_edge.pose_head import pose_from_outputs, rotation_from_rot9

BATCH_SHAPES = [(), (1,), (3, 1, 2)]
finite = st.floats(-10.0, 10.0, allow_nan=False, width=64)


def _random_rotation(rng: np.random.Generator, shape: tuple[int, ...] = ()) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((*shape, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    flip = np.linalg.det(q) < 0
    q[flip, :, 0] *= -1
    return q


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_output_is_a_proper_rotation(shape: tuple[int, ...], seed: int) -> None:
    rot9 = np.random.default_rng(seed).standard_normal((*shape, 9)) * 3
    rotation = rotation_from_rot9(rot9)
    assert rotation.shape == (*shape, 3, 3)
    assert not np.isnan(rotation).any()
    np.testing.assert_allclose(
        rotation @ np.swapaxes(rotation, -1, -2), np.broadcast_to(np.eye(3), rotation.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scales=arrays(np.float64, 3, elements=st.floats(0.01, 100.0)))
def test_rotation_with_scaled_rows_is_recovered(seed: int, scales: np.ndarray) -> None:
    """Row normalisation undoes any positive row scaling, so a scaled rotation maps back to itself."""
    rotation = _random_rotation(np.random.default_rng(seed))
    np.testing.assert_allclose(rotation_from_rot9((rotation * scales[:, None]).reshape(9)), rotation, atol=1e-9)


def test_near_identity_and_reflection_inputs() -> None:
    near = np.eye(3) + 1e-7 * np.random.default_rng(0).standard_normal((3, 3))
    np.testing.assert_allclose(rotation_from_rot9(near.reshape(9)), np.eye(3), atol=1e-6)
    reflection = np.diag([1.0, 1.0, -1.0])
    rotation = rotation_from_rot9(reflection.reshape(9))
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)


@given(arrays(np.float64, 9, elements=finite))
@settings(max_examples=100, deadline=None)
def test_never_nan_for_finite_input(rot9: np.ndarray) -> None:
    assert np.isfinite(rotation_from_rot9(rot9)).all()


def test_pose_layout_and_dtype() -> None:
    rng = np.random.default_rng(3)
    rot9, t = rng.standard_normal((2, 9)).astype(np.float32), rng.standard_normal((2, 3)).astype(np.float32)
    pose = pose_from_outputs(rot9, t)
    assert pose.shape == (2, 4, 4) and pose.dtype == np.float64
    np.testing.assert_array_equal(pose[:, 3], [[0, 0, 0, 1]] * 2)
    np.testing.assert_array_equal(pose[:, :3, 3], t.astype(np.float64))
    np.testing.assert_allclose(pose[:, :3, :3], rotation_from_rot9(rot9))


def test_matches_official_pose_head_on_fixture() -> None:
    outputs = np.load(TINY_A / "outputs.npz")
    for stream in ("ij", "ji"):
        pose = pose_from_outputs(outputs[f"pose_rot9_{stream}"][0], outputs[f"pose_t_{stream}"][0])
        reference = outputs[f"pose_{stream}"][0]
        assert np.abs(pose - reference).max() / np.abs(reference).max() <= 2e-5
