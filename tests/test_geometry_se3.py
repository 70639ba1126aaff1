"""SE(3) helpers: group identities on random rigid transforms, and the bits of the formulas they replaced.

Rigid transforms are drawn as Sim(3) exponentials with σ = 0 over the group suite's tangent kinds
(generic, tiny, near π, identity) and batch shapes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_geometry_groups import BATCH_SHAPES, assert_close, sample_tangent

from vista_edge.geometry import se3, sim3, so3

KINDS = ["generic", "tiny", "near_pi", "identity"]
seeds = st.integers(min_value=0, max_value=2**31 - 1)


def random_rigid(shape: tuple[int, ...], kind: str, rng: np.random.Generator) -> np.ndarray:
    xi = sample_tangent(sim3, shape, kind, rng)
    xi[..., 6] = 0.0
    return se3.from_rotation_translation(so3.exp(xi[..., 3:6]), 3.0 * xi[..., 0:3])


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_inverse_and_compose_identities(shape, kind, seed):
    rng = np.random.default_rng(seed)
    A, B = random_rigid(shape, kind, rng), random_rigid(shape, kind, rng)
    eye = np.broadcast_to(np.eye(4), (*shape, 4, 4))
    tol = 1e-15 * max(1.0, np.abs(A).max(), np.abs(B).max())  # a few roundings of the largest entry
    assert_close(se3.compose(A, se3.inverse(A)), eye, atol=10 * tol)
    assert_close(se3.compose(se3.inverse(A), A), eye, atol=10 * tol)
    assert_close(se3.inverse(se3.inverse(A)), A, atol=10 * tol)
    assert_close(se3.inverse(se3.compose(A, B)), se3.compose(se3.inverse(B), se3.inverse(A)), atol=100 * tol)
    assert_close(se3.inverse(A), sim3.inverse(A), atol=10 * tol)  # a rigid transform is a similarity with s = 1
    p = rng.standard_normal((*shape, 5, 3))
    assert_close(se3.act(se3.inverse(A), se3.act(A, p)), p, atol=100 * tol)


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_from_rotation_translation_round_trips(shape, seed):
    rng = np.random.default_rng(seed)
    R = so3.exp(rng.standard_normal((*shape, 3)))
    t = rng.standard_normal((*shape, 3))
    T = se3.from_rotation_translation(R, t)
    assert T.shape == (*shape, 4, 4) and T.dtype == np.float64
    assert_close(T[..., :3, :3], R, atol=0)
    assert_close(T[..., :3, 3], t, atol=0)
    assert_close(T[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (*shape, 4)), atol=0)
    pose, scale = sim3.split(T)
    assert_close(pose, T, atol=1e-15)
    assert_close(scale, np.ones(shape), atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(seed=seeds)
def test_bits_of_the_replaced_rigid_formulas(seed):
    """inverse is [[Rᵀ, -Rᵀ t]] and act is `p @ Rᵀ + t` to the bit, as every copy computed them."""
    rng = np.random.default_rng(seed)
    T = random_rigid((), "generic", rng)
    R, t = T[:3, :3], T[:3, 3]
    expected = np.eye(4)
    expected[:3, :3], expected[:3, 3] = R.T, -R.T @ t
    np.testing.assert_array_equal(se3.inverse(T), expected)
    p = 10.0 * rng.standard_normal((40, 3))
    np.testing.assert_array_equal(se3.act(T, p), p @ R.T + t)
    np.testing.assert_array_equal(
        se3.inverse(T.astype(np.float32))[:3, 3], -R.T.astype(np.float32) @ t.astype(np.float32)
    )


def test_compose_and_act_are_sim3s():
    assert se3.compose is sim3.compose and se3.act is sim3.act
