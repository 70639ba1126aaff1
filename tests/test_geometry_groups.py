"""One property suite for every group (Sophus `LieGroupTests`, jaxlie `test_group_axioms.py`).

Hypothesis draws seeds; each seed samples a batch of tangents of one of several kinds (generic,
tiny, near π, far from unit scale) for every group × batch shape.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from vista_edge.geometry import sim3, so3

GROUPS = [so3, sim3]
BATCH_SHAPES = [(), (1,), (3, 1, 2)]
KINDS = ["generic", "tiny", "near_pi", "far_scale", "identity"]
seeds = st.integers(min_value=0, max_value=2**31 - 1)


def sample_tangent(group, shape: tuple[int, ...], kind: str, rng: np.random.Generator) -> np.ndarray:
    """Tangents with rotation angle < π (away from the cut locus unless kind == near_pi)."""
    phi_dir = rng.standard_normal((*shape, 3))
    phi_dir /= np.linalg.norm(phi_dir, axis=-1, keepdims=True)
    angle = {
        "generic": rng.uniform(0.0, 2.5, shape),
        "tiny": 10.0 ** rng.uniform(-9, -4, shape),
        "near_pi": np.pi - 10.0 ** rng.uniform(-7, -3, shape),
        "far_scale": rng.uniform(0.0, 2.5, shape),
        "identity": np.zeros(shape),
    }[kind]
    phi = angle[..., None] * phi_dir
    if group is so3:
        return phi
    rho_scale = {"tiny": 1e-7, "identity": 0.0}.get(kind, 1.0)
    rho = rho_scale * rng.standard_normal((*shape, 3))
    sigma = {
        "generic": rng.uniform(-0.5, 0.5, shape),
        "tiny": 10.0 ** rng.uniform(-9, -5, shape) * rng.choice([-1, 1], shape),
        "near_pi": rng.uniform(-0.1, 0.1, shape),
        "far_scale": rng.uniform(2.0, 3.0, shape) * rng.choice([-1, 1], shape),
        "identity": np.zeros(shape),
    }[kind]
    return np.concatenate([rho, phi, sigma[..., None]], axis=-1)


def assert_close(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b)), "NaN or inf in a group result"
    np.testing.assert_allclose(a, b, atol=atol, rtol=0)


def numerical_jacobian(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of f: R^n -> R^m at x (unbatched), (m, n)."""
    columns = [(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))]
    return np.stack(columns, axis=-1)


@pytest.mark.parametrize("group", GROUPS, ids=["so3", "sim3"])
@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_exp_log_round_trips(group, shape, kind, seed):
    rng = np.random.default_rng(seed)
    xi = sample_tangent(group, shape, kind, rng)
    T = group.exp(xi)
    matrix = (3, 3) if group is so3 else (4, 4)
    assert T.shape == (*shape, *matrix)
    assert_close(group.exp(group.log(T)), T, atol=1e-12)
    if kind == "near_pi":  # log is unique only up to the sign of the axis at exactly π
        assert_close(
            np.linalg.norm(group.log(T)[..., 3:6] if group is sim3 else group.log(T), axis=-1),
            np.linalg.norm(xi[..., 3:6] if group is sim3 else xi, axis=-1),
            atol=1e-9,
        )
    else:
        assert_close(group.log(T), xi, atol=1e-10)


@pytest.mark.parametrize("group", GROUPS, ids=["so3", "sim3"])
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_exp_matches_matrix_exponential_of_hat(group, kind, seed):
    xi = sample_tangent(group, (), kind, np.random.default_rng(seed))
    assert_close(group.exp(xi), expm(group.hat(xi)), atol=1e-11 * max(1.0, np.abs(expm(group.hat(xi))).max()))
    assert_close(group.vee(group.hat(xi)), xi, atol=1e-15)


@pytest.mark.parametrize("group", GROUPS, ids=["so3", "sim3"])
@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_group_axioms(group, shape, seed):
    rng = np.random.default_rng(seed)
    A, B, C = (group.exp(sample_tangent(group, shape, "generic", rng)) for _ in range(3))
    eye = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    assert_close(group.compose(A, group.inverse(A)), eye, atol=1e-12)
    assert_close(group.compose(group.compose(A, B), C), group.compose(A, group.compose(B, C)), atol=1e-11)
    assert_close(group.inverse(group.compose(A, B)), group.compose(group.inverse(B), group.inverse(A)), atol=1e-11)


@pytest.mark.parametrize("group", GROUPS, ids=["so3", "sim3"])
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_adjoint_identity(group, kind, seed):
    """T·Exp(ξ)·T⁻¹ = Exp(Ad(T) ξ), and Ad is a homomorphism."""
    rng = np.random.default_rng(seed)
    T = group.exp(sample_tangent(group, (), kind, rng))
    U = group.exp(sample_tangent(group, (), "generic", rng))
    xi = 0.3 * sample_tangent(group, (), "generic", rng)
    lhs = group.compose(group.compose(T, group.exp(xi)), group.inverse(T))
    assert_close(lhs, group.exp(group.adjoint(T) @ xi), atol=1e-9 * max(1.0, np.abs(lhs).max()))
    assert_close(group.adjoint(group.compose(T, U)), group.adjoint(T) @ group.adjoint(U), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_sim3_small_adjoint_is_the_lie_bracket(seed):
    rng = np.random.default_rng(seed)
    x, y = (sample_tangent(sim3, (), "generic", rng) for _ in range(2))
    X, Y = sim3.hat(x), sim3.hat(y)
    assert_close(sim3.hat(sim3.ad(x) @ y), X @ Y - Y @ X, atol=1e-12)
    assert_close(expm(sim3.ad(x)), sim3.adjoint(sim3.exp(x)), atol=1e-9)


@pytest.mark.parametrize("group", GROUPS, ids=["so3", "sim3"])
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=10, deadline=None)
@given(seed=seeds)
def test_jacobians_match_finite_differences(group, kind, seed):
    """Jr: Exp(ξ+δ) = Exp(ξ)Exp(Jr δ); Jl: Exp(ξ+δ) = Exp(Jl δ)Exp(ξ); inverses: d Log(Exp(ξ)Exp(δ))/dδ."""
    xi = sample_tangent(group, (), kind, np.random.default_rng(seed))
    if kind == "near_pi":
        xi = xi * (3.0 / np.pi)  # keep the finite differences of log off the cut locus
    T = group.exp(xi)
    Jr = numerical_jacobian(lambda d: group.log(group.compose(group.inverse(T), group.exp(xi + d))), np.zeros_like(xi))
    Jl = numerical_jacobian(lambda d: group.log(group.compose(group.exp(xi + d), group.inverse(T))), np.zeros_like(xi))
    Jr_inv = numerical_jacobian(lambda d: group.log(group.compose(T, group.exp(d))), np.zeros_like(xi))
    Jl_inv = numerical_jacobian(lambda d: group.log(group.compose(group.exp(d), T)), np.zeros_like(xi))
    scale = max(1.0, np.abs(Jr_inv).max())
    assert_close(group.right_jacobian(xi), Jr, atol=1e-7 * scale)
    assert_close(group.left_jacobian(xi), Jl, atol=1e-7 * scale)
    assert_close(group.right_jacobian_inverse(xi), Jr_inv, atol=1e-7 * scale)
    assert_close(group.left_jacobian_inverse(xi), Jl_inv, atol=1e-7 * scale)
    eye = np.eye(len(xi))
    assert_close(group.right_jacobian(xi) @ group.right_jacobian_inverse(xi), eye, atol=1e-10)


@pytest.mark.parametrize("group", GROUPS, ids=["so3", "sim3"])
@settings(max_examples=20, deadline=None)
@given(seed=seeds)
def test_action_on_points_composes(group, seed):
    rng = np.random.default_rng(seed)
    A, B = (group.exp(sample_tangent(group, (4,), "far_scale", rng)) for _ in range(2))
    p = rng.standard_normal((4, 5, 3))  # a set of 5 points per transform
    assert_close(group.act(group.compose(A, B), p), group.act(A, group.act(B, p)), atol=1e-9 * np.abs(A).max() ** 2)
    assert_close(group.act(A[0], p[0]), group.act(A, p)[0], atol=0)  # one transform, one set


def test_sim3_conversions_round_trip():
    rng = np.random.default_rng(0)
    R = so3.exp(rng.standard_normal((5, 3)))
    t = rng.standard_normal((5, 3))
    s = np.exp(rng.uniform(-3, 3, 5))
    T = sim3.from_rotation_translation_scale(R, t, s)
    assert_close(sim3.rotation(T), R, atol=1e-14)
    assert_close(sim3.translation(T), t, atol=0)
    assert_close(sim3.scale(T), s, atol=1e-12 * s.max())
    assert_close(sim3.act(T, np.zeros((5, 1, 3)))[:, 0], t, atol=0)
    np.testing.assert_allclose(sim3.identity((2,)), np.broadcast_to(np.eye(4), (2, 4, 4)))


def test_tangent_order_is_rho_phi_sigma():
    """Pure translation, rotation and scale land in their documented slots."""
    T = sim3.from_rotation_translation_scale(np.eye(3), [1.0, 2.0, 3.0], 1.0)
    assert_close(sim3.log(T), [1, 2, 3, 0, 0, 0, 0], atol=1e-15)
    T = sim3.from_rotation_translation_scale(so3.exp([0.0, 0.0, 0.5]), np.zeros(3), 1.0)
    assert_close(sim3.log(T), [0, 0, 0, 0, 0, 0.5, 0], atol=1e-15)
    T = sim3.from_rotation_translation_scale(np.eye(3), np.zeros(3), np.e)
    assert_close(sim3.log(T), [0, 0, 0, 0, 0, 0, 1], atol=1e-15)


def test_so3_log_at_exactly_pi_is_finite_and_exponentiates_back():
    for axis in np.eye(3):
        R = so3.exp(np.pi * axis)
        phi = so3.log(R)
        assert np.all(np.isfinite(phi))
        assert_close(np.linalg.norm(phi), np.pi, atol=1e-12)
        assert_close(so3.exp(phi), R, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_sim3_matrix_free_products_equal_the_matrices(kind, seed):
    """The gradient's Jr⁻ᵀ v and Ad(T)ᵀ y, applied without forming the matrices, match them."""
    rng = np.random.default_rng(seed)
    xi = sample_tangent(sim3, (6,), kind, rng)
    v = rng.standard_normal((6, 7))
    expected = np.einsum("nji,nj->ni", np.linalg.inv(sim3.right_jacobian(xi)), v)
    assert_close(
        sim3.right_jacobian_inverse_transpose_apply(xi, v), expected, atol=1e-9 * max(1.0, np.abs(expected).max())
    )
    T = sim3.exp(sample_tangent(sim3, (6,), kind, rng))
    assert_close(
        sim3.adjoint_transpose_apply(T, v),
        np.einsum("nji,nj->ni", sim3.adjoint(T), v),
        atol=1e-9 * np.abs(T).max() ** 2,
    )
