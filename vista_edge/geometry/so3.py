"""SO(3): rotations as (..., 3, 3) matrices, tangent = rotation vector φ (..., 3), in the style of Sophus `so3.hpp`.

Invariant: every matrix this module returns is orthonormal with determinant +1 (to rounding).
DoF 3; the tangent φ = θ·n (axis n, angle θ ∈ [0, π]); hat(φ) = [φ]×; exp(φ) = R.
Jacobians follow Sophus / Barfoot: Exp(φ + δ) ≈ Exp(φ)·Exp(Jr(φ) δ) ≈ Exp(Jl(φ) δ)·Exp(φ).
All functions are pure, vectorised over leading axes and free of Python loops.
"""

from __future__ import annotations

import numpy as np

from vista_edge.geometry import _series

DOF = 3

#: Above this angle log() reads the axis from the symmetric part of R (sin θ ≈ 0 there).
_NEAR_PI_COS = -0.9


def hat(phi: np.ndarray) -> np.ndarray:
    """[φ]×, the skew matrix with [φ]× p = φ × p."""
    phi = np.asarray(phi, dtype=float)
    x, y, z = phi[..., 0], phi[..., 1], phi[..., 2]
    zero = np.zeros_like(x)
    return np.stack(
        [np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)],
        axis=-2,
    )


def vee(Omega: np.ndarray) -> np.ndarray:
    """Inverse of hat (reads the skew part; a symmetric part is ignored)."""
    return 0.5 * np.stack(
        [Omega[..., 2, 1] - Omega[..., 1, 2], Omega[..., 0, 2] - Omega[..., 2, 0], Omega[..., 1, 0] - Omega[..., 0, 1]],
        axis=-1,
    )


def _theta(phi: np.ndarray) -> np.ndarray:
    return np.linalg.norm(phi, axis=-1)


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: R = I + sin θ/θ Ω + (1 - cos θ)/θ² Ω² (Sophus `SO3::exp`), with Ω² = φφᵀ - θ²I."""
    phi = np.asarray(phi, dtype=float)
    theta2 = np.einsum("...i,...i->...", phi, phi)
    theta = np.sqrt(theta2)
    b = _series.one_minus_cos_over_theta2(theta)
    R = b[..., None, None] * (phi[..., :, None] * phi[..., None, :]) + _series.sin_over_theta(theta)[
        ..., None, None
    ] * hat(phi)
    R += (1.0 - b * theta2)[..., None, None] * np.eye(3)
    return R


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R with θ ∈ [0, π] (Sophus `SO3::logAndTheta`).

    θ = atan2(‖v‖, (tr R - 1)/2) with v = vee(R - Rᵀ) = sin θ·n (well conditioned at any angle);
    near π the axis comes from the symmetric part (1 - cos θ) n nᵀ = (R + Rᵀ)/2 - cos θ I, signed by v.
    """
    R = np.asarray(R, dtype=float)
    v = vee(R)  # sin θ · n
    sin_t = np.linalg.norm(v, axis=-1)
    cos_t = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    theta = np.arctan2(sin_t, cos_t)
    # Regular branch: φ = θ/sin θ · v.
    phi = (1.0 / _series.sin_over_theta(theta))[..., None] * v
    near_pi = cos_t < _NEAR_PI_COS
    if near_pi.any():
        phi[near_pi] = _log_near_pi(R[near_pi], v[near_pi], cos_t[near_pi], theta[near_pi])
    return phi


def _log_near_pi(R: np.ndarray, v: np.ndarray, cos_t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Near π the axis comes from the largest column of the symmetric part, signed by v = sin θ·n."""
    S = 0.5 * (R + np.swapaxes(R, -1, -2)) - cos_t[..., None, None] * np.eye(3)
    k = np.argmax(np.diagonal(S, axis1=-2, axis2=-1), axis=-1)
    column = np.take_along_axis(S, k[..., None, None], axis=-1)[..., 0]
    norm = np.linalg.norm(column, axis=-1, keepdims=True)
    axis = column / np.where(norm > 0, norm, 1.0)
    sign = np.where(np.sum(axis * v, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return theta[..., None] * sign * axis


def angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle θ = ‖log R‖ ∈ [0, π] (...): accurate near 0, where arccos((tr R - 1)/2) is not."""
    return np.linalg.norm(log(R), axis=-1)


def inverse(R: np.ndarray) -> np.ndarray:
    """R⁻¹ = Rᵀ."""
    return np.swapaxes(R, -1, -2)


def compose(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """R1·R2."""
    return np.asarray(R1) @ np.asarray(R2)


def act(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotate point sets: p_a = a_R_b · p_b for points (..., N, 3), one set per rotation (..., 3, 3)."""
    return np.asarray(p) @ np.swapaxes(R, -1, -2)


def project(M: np.ndarray) -> np.ndarray:
    """The rotation nearest to M (..., 3, 3) in the Frobenius norm (orthogonal Procrustes).

    M = U S Vᵀ -> R = U diag(1, 1, d) Vᵀ with d = sign det(U Vᵀ) (1 where that is 0): a proper
    rotation even where M holds a reflection. Used to average rotations (project their sum) and
    to snap drifted poses back onto the group.
    """
    return polar(M)[0]


def polar(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, σ): R = project(M), and M's singular values (..., 3) with the last signed by R's reflection fix.

    Σσ = tr(Rᵀ M), so mean(σ)·R is the similarity nearest to M (`sim3.nearest`); σ₃ < 0 flags a
    reflection in M (the Umeyama alignment's sign fix).
    """
    u, singular, vt = np.linalg.svd(M)
    det = np.linalg.det(u @ vt)
    fix = np.ones((*det.shape, 3))
    fix[..., 2] = np.sign(det) + (det == 0)
    return (u * fix[..., None, :]) @ vt, singular * fix


def adjoint(R: np.ndarray) -> np.ndarray:
    """Ad(R) = R: R·Exp(δ)·Rᵀ = Exp(R δ)."""
    return np.asarray(R, dtype=float)


def left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Jl(φ) = I + (1 - cos θ)/θ² Ω + (θ - sin θ)/θ³ Ω²."""
    phi = np.asarray(phi, dtype=float)
    theta = _theta(phi)[..., None, None]
    Omega = hat(phi)
    return (
        np.eye(3)
        + _series.one_minus_cos_over_theta2(theta) * Omega
        + _series.theta_minus_sin_over_theta3(theta) * (Omega @ Omega)
    )


def left_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """Jl(φ)⁻¹ = I - ½Ω + (1/θ² - (1 + cos θ)/(2θ sin θ)) Ω² (singular at θ = π)."""
    phi = np.asarray(phi, dtype=float)
    theta = _theta(phi)[..., None, None]
    Omega = hat(phi)
    return np.eye(3) - 0.5 * Omega + _series.so3_jacobian_inverse_coefficient(theta) * (Omega @ Omega)


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Jr(φ) = Jl(-φ)."""
    return left_jacobian(-np.asarray(phi, dtype=float))


def right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """Jr(φ)⁻¹ = Jl(-φ)⁻¹: d Log(R·Exp(δ))/dδ at δ = 0."""
    return left_jacobian_inverse(-np.asarray(phi, dtype=float))
