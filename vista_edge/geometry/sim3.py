"""Sim(3): similarities as (..., 4, 4) matrices [[sR, t], [0, 1]], in the style of Sophus `sim3.hpp`.

Invariant: the top-left block is s·R with s > 0 and R ∈ SO(3); the last row is [0, 0, 0, 1].
DoF 7; tangent ξ = (rho, phi, sigma) (..., 7) = [translation part, rotation vector, log scale] —
the order of the official ViSTA residual, of Sophus (upsilon, omega, sigma) and of lietorch.
(GTSAM's `Similarity3` orders its tangent (w, u, lambda): rotation first.)

    hat(ξ) = [[Ω + σI, ρ], [0, 0]],  Ω = [φ]×
    exp(ξ) = [[e^σ R(φ), W(φ, σ) ρ], [0, 1]],  W = ∫₀¹ e^{σs} R(sφ) ds

Jacobians: Exp(ξ + δ) ≈ Exp(ξ)·Exp(Jr(ξ) δ) ≈ Exp(Jl(ξ) δ)·Exp(ξ), with Jr(ξ) = φ₁(-ad ξ) and
Jl(ξ) = φ₁(ad ξ), φ₁(M) = Σ Mⁿ/(n+1)!. Pure functions, vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np

from vista_edge.geometry import _series, so3

DOF = 7
RHO = slice(0, 3)
PHI = slice(3, 6)
SIGMA = 6


def identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity similarities of batch shape `shape`."""
    return np.broadcast_to(np.eye(4), (*shape, 4, 4)).copy()


def from_rotation_translation_scale(R: np.ndarray, t: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """[[sR, t], [0, 1]] from R (..., 3, 3), t (..., 3) and s (...)."""
    R = np.asarray(R, dtype=float)
    s = np.asarray(s, dtype=float)
    T = identity(R.shape[:-2])
    T[..., :3, :3] = s[..., None, None] * R
    T[..., :3, 3] = t
    return T


def from_scale(s: np.ndarray | float) -> np.ndarray:
    """Sim3(I, 0, s) = diag(s, s, s, 1) for scales s (...): the scale edge's measurement."""
    s = np.asarray(s, dtype=float)
    T = identity(s.shape)
    diagonal = np.arange(3)
    T[..., diagonal, diagonal] = s[..., None]
    return T


def scale(T: np.ndarray) -> np.ndarray:
    """s = det(sR)^(1/3) (the determinant by the triple product: no LU per matrix)."""
    M = np.asarray(T, dtype=float)[..., :3, :3]
    det = np.einsum("...i,...i->...", M[..., 0], np.cross(M[..., 1], M[..., 2]))
    return np.cbrt(det)


def rotation(T: np.ndarray) -> np.ndarray:
    """R = sR / s."""
    return np.asarray(T)[..., :3, :3] / scale(T)[..., None, None]


def translation(T: np.ndarray) -> np.ndarray:
    """t, the last column."""
    return np.asarray(T)[..., :3, 3]


def split(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rigid [[R, t], [0, 1]], s): the pose with its scale dropped, and the scale.

    A world_T_cam Sim(3) maps pass units to the world: R and t place the camera, s sizes its depth.
    """
    T = np.asarray(T, dtype=float)
    s = scale(T)
    return from_rotation_translation_scale(T[..., :3, :3] / s[..., None, None], T[..., :3, 3], 1.0), s


def nearest(M: np.ndarray) -> np.ndarray:
    """The similarity nearest to a (..., 4, 4) whose top-left block has drifted from s·R.

    sR -> mean(σ)·project(sR) (so3.polar), last row reset to [0, 0, 0, 1], t kept: products of
    float32 passes are snapped back onto the group before they enter the pose graph.
    """
    M = np.asarray(M, dtype=float)
    R, singular = so3.polar(M[..., :3, :3])
    return from_rotation_translation_scale(R, M[..., :3, 3], np.mean(singular, axis=-1))


def hat(xi: np.ndarray) -> np.ndarray:
    """[[Ω + σI, ρ], [0, 0]]."""
    xi = np.asarray(xi, dtype=float)
    X = np.zeros((*xi.shape[:-1], 4, 4))
    X[..., :3, :3] = so3.hat(xi[..., PHI]) + xi[..., SIGMA, None, None] * np.eye(3)
    X[..., :3, 3] = xi[..., RHO]
    return X


def vee(X: np.ndarray) -> np.ndarray:
    """Inverse of hat."""
    X = np.asarray(X, dtype=float)
    sigma = np.trace(X[..., :3, :3], axis1=-2, axis2=-1) / 3.0
    return np.concatenate([X[..., :3, 3], so3.vee(X[..., :3, :3]), sigma[..., None]], axis=-1)


def _w_apply(phi: np.ndarray, sigma: np.ndarray, v: np.ndarray, inverse: bool = False) -> np.ndarray:
    """W(φ, σ) v, or W⁻¹ v, on vectors (..., 3) without forming a matrix.

    W⁻¹ lies in the same algebra span{I, Ω, Ω²} (Ω³ = -θ²Ω): W⁻¹ = a·I + b·Ω + c·Ω² with
    a = 1/A, b = -B/D, c = (B² - P·C)/(A·D), P = A - θ²C, D = P² + θ²B² > 0 — a few scalar
    operations per tangent instead of a batched 3x3 solve (the pose-graph residual's hot path).
    """
    theta2 = np.einsum("...i,...i->...", phi, phi)
    A, B, C = _series.sim3_w_coefficients(np.sqrt(theta2), np.asarray(sigma, dtype=float))
    if inverse:
        P = A - theta2 * C
        D = P * P + theta2 * B * B
        A, B, C = 1.0 / A, -B / D, (B * B - P * C) / (A * D)
    cross = np.cross(phi, v)
    return A[..., None] * v + B[..., None] * cross + C[..., None] * np.cross(phi, cross)


def exp(xi: np.ndarray) -> np.ndarray:
    """Exp: (..., 7) tangent (rho, phi, sigma) -> (..., 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    phi, sigma = xi[..., PHI], xi[..., SIGMA]
    t = _w_apply(phi, sigma, xi[..., RHO])
    return from_rotation_translation_scale(so3.exp(phi), t, np.exp(sigma))


def log(T: np.ndarray) -> np.ndarray:
    """Log: (..., 4, 4) -> (..., 7), θ ∈ [0, π]; ρ = W(φ, σ)⁻¹ t."""
    T = np.asarray(T, dtype=float)
    s = scale(T)
    phi = so3.log(T[..., :3, :3] / s[..., None, None])
    sigma = np.log(s)
    rho = _w_apply(phi, sigma, T[..., :3, 3], inverse=True)
    return np.concatenate([rho, phi, sigma[..., None]], axis=-1)


def inverse(T: np.ndarray) -> np.ndarray:
    """[[R^T/s, -R^T t/s], [0, 1]]."""
    T = np.asarray(T, dtype=float)
    s = scale(T)
    sR_inv = np.swapaxes(T[..., :3, :3], -1, -2) / (s * s)[..., None, None]
    out = identity(T.shape[:-2])
    out[..., :3, :3] = sR_inv
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", sR_inv, T[..., :3, 3])
    return out


def compose(T1: np.ndarray, T2: np.ndarray) -> np.ndarray:
    """T1·T2 (a_T_b · b_T_c = a_T_c)."""
    return np.asarray(T1) @ np.asarray(T2)


def act(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """p_a = a_T_b · p_b = s R p_b + t for point sets (..., N, 3), one set per transform (..., 4, 4).

    As `p @ (sR)ᵀ + t` (one matrix product per set) in the inputs' dtypes, as every point-cloud caller had it.
    """
    T = np.asarray(T)
    return np.asarray(p) @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


def adjoint(T: np.ndarray) -> np.ndarray:
    """Ad(T) (..., 7, 7) with T·Exp(ξ)·T⁻¹ = Exp(Ad(T) ξ): [[sR, [t]×R, -t], [0, R, 0], [0, 0, 1]]."""
    T = np.asarray(T, dtype=float)
    s = scale(T)
    R = T[..., :3, :3] / s[..., None, None]
    t = T[..., :3, 3]
    A = np.zeros((*T.shape[:-2], 7, 7))
    A[..., RHO, RHO] = T[..., :3, :3]
    A[..., RHO, PHI] = so3.hat(t) @ R
    A[..., RHO, SIGMA] = -t
    A[..., PHI, PHI] = R
    A[..., SIGMA, SIGMA] = 1.0
    return A


def ad(xi: np.ndarray) -> np.ndarray:
    """Small adjoint ad(ξ) (..., 7, 7), hat(ad(ξ) η) = [hat ξ, hat η]: [[Ω + σI, [ρ]×, -ρ], [0, Ω, 0], [0, 0, 0]]."""
    xi = np.asarray(xi, dtype=float)
    A = np.zeros((*xi.shape[:-1], 7, 7))
    Omega = so3.hat(xi[..., PHI])
    A[..., RHO, RHO] = Omega + xi[..., SIGMA, None, None] * np.eye(3)
    A[..., RHO, PHI] = so3.hat(xi[..., RHO])
    A[..., RHO, SIGMA] = -xi[..., RHO]
    A[..., PHI, PHI] = Omega
    return A


def left_jacobian(xi: np.ndarray) -> np.ndarray:
    """Jl(ξ) = φ₁(ad ξ): Exp(ξ + δ) ≈ Exp(Jl δ)·Exp(ξ)."""
    return _series.phi1_and_exp(ad(xi))[0]


def right_jacobian(xi: np.ndarray) -> np.ndarray:
    """Jr(ξ) = φ₁(-ad ξ): Exp(ξ + δ) ≈ Exp(ξ)·Exp(Jr δ)."""
    return _series.phi1_and_exp(-ad(xi))[0]


def left_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """Jl(ξ)⁻¹: d Log(Exp(δ)·Exp(ξ))/dδ at δ = 0."""
    return np.linalg.inv(left_jacobian(xi))


def _bernoulli_orders(xi: np.ndarray) -> np.ndarray:
    """Per tangent (E, 7): how many even Bernoulli terms its series needs (0 = use the exact inverse).

    b = 2‖ξ‖₁ bounds ‖ad ξ‖∞ (every row of ad holds each component at most twice); the series is
    used where b ≤ 1. The truncation after order 2k is about 2·(b/2π)^(2k); each tangent gets the
    smallest k putting it below 1e-16 (a pose graph near its optimum needs k ≈ 3-5, not 10).
    """
    bound = 2.0 * np.abs(xi).sum(axis=-1)
    ratio = np.maximum(bound / (2.0 * np.pi), 1e-300)
    order = np.clip(np.ceil(np.log(5e-17) / (2.0 * np.log(ratio))), 1, len(_BERNOULLI_EVEN) - 1).astype(np.int64)
    return np.where(bound <= _BERNOULLI_RADIUS, order, 0)


def _by_order(evaluate, xi: np.ndarray, *extra: np.ndarray) -> np.ndarray:
    """evaluate(order, xi, *extra) on each group of tangents (rows) sharing a series order, reassembled."""
    order = _bernoulli_orders(xi)
    orders = np.unique(order).tolist()
    if len(orders) == 1:
        return evaluate(orders[0], xi, *extra)
    out = None
    for k in orders:
        rows = np.flatnonzero(order == k)
        part = evaluate(k, xi[rows], *(x[rows] for x in extra))
        if out is None:
            out = np.empty((len(xi), *part.shape[1:]))
        out[rows] = part
    return out


def right_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """Jr(ξ)⁻¹ = Σ Bₙ/n! (-ad ξ)ⁿ: d Log(Exp(ξ)·Exp(δ))/dδ at δ = 0 (the pose-graph residual Jacobian).

    Where 2‖ξ‖₁ ≤ 1 the Bernoulli series (even part by Horner in ad², truncation < 1e-16, order
    chosen per tangent) is used, as cheap as a few 7x7 products; elsewhere the exact inverse of φ₁(-ad ξ).
    """
    xi = np.asarray(xi, dtype=float)
    flat = xi.reshape(-1, DOF)
    return _by_order(_jr_inverse_of_order, flat).reshape(*xi.shape[:-1], DOF, DOF)


def _jr_inverse_of_order(order: int, xi: np.ndarray) -> np.ndarray:
    if order == 0:
        return np.linalg.inv(right_jacobian(xi))
    A = ad(xi)
    A2 = A @ A
    coefficients = _BERNOULLI_EVEN[: order + 1]
    even = np.eye(7) * coefficients[-1]
    for coefficient in coefficients[-2::-1]:
        even = np.eye(7) * coefficient + A2 @ even
    return even + 0.5 * A


def _ad_transpose_apply(rho: np.ndarray, phi: np.ndarray, sigma: np.ndarray, u: np.ndarray) -> np.ndarray:
    """ad(ξ)ᵀ u on component rows (7, E): [(Ω+σI)ᵀu_ρ, [ρ]×ᵀu_ρ + Ωᵀu_φ, -ρ·u_ρ] via cross products."""
    u_rho, u_phi = u[0:3], u[3:6]
    out = np.empty_like(u)
    out[0:3] = sigma * u_rho - _cross_rows(phi, u_rho)
    out[3:6] = -_cross_rows(rho, u_rho) - _cross_rows(phi, u_phi)
    out[6] = -(rho[0] * u_rho[0] + rho[1] * u_rho[1] + rho[2] * u_rho[2])
    return out


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for vectors stored as rows (3, E)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def right_jacobian_inverse_transpose_apply(xi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Jr(ξ)⁻ᵀ v for batches (E, 7) without forming the matrix: Horner on ad(ξ)ᵀ products.

    The pose-graph gradient needs only this product; ad(ξ)ᵀ u is applied through its block
    structure (cross products on contiguous component rows), several times cheaper than the matrix.
    """
    xi = np.asarray(xi, dtype=float).reshape(-1, 7)
    v = np.asarray(v, dtype=float).reshape(-1, 7)
    return _by_order(_jr_inverse_transpose_apply_of_order, xi, v)


def _jr_inverse_transpose_apply_of_order(order: int, xi: np.ndarray, v: np.ndarray) -> np.ndarray:
    if order == 0:
        return np.linalg.solve(np.swapaxes(right_jacobian(xi), -1, -2), v[..., None])[..., 0]
    even = _BERNOULLI_EVEN[: order + 1]
    coefficients = [0.0] * (2 * len(even) - 1)
    coefficients[::2] = even
    coefficients[1] = 0.5
    rows, v_rows = np.ascontiguousarray(xi.T), np.ascontiguousarray(v.T)
    rho, phi, sigma = rows[0:3], rows[3:6], rows[6]
    out = coefficients[-1] * v_rows
    for coefficient in coefficients[-2::-1]:
        out = coefficient * v_rows + _ad_transpose_apply(rho, phi, sigma, out)
    return out.T.copy()


def adjoint_transpose_apply(T: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ad(T)ᵀ y (E, 7) without forming Ad: [s Rᵀy_ρ, Rᵀ(y_φ - t × y_ρ), y_σ - t·y_ρ]."""
    T = np.asarray(T, dtype=float)
    sR, t = T[..., :3, :3], T[..., :3, 3]
    s = scale(T)
    y_rho = y[..., 0:3]
    out = np.empty_like(y)
    out[..., 0:3] = np.einsum("...ji,...j->...i", sR, y_rho)
    out[..., 3:6] = np.einsum("...ji,...j->...i", sR, y[..., 3:6] - np.cross(t, y_rho)) / s[..., None]
    out[..., 6] = y[..., 6] - np.einsum("...i,...i->...", t, y_rho)
    return out


_BERNOULLI_RADIUS = 1.0
#: B_2k/(2k)! for k = 0..10 (B_0 = 1, B_2 = 1/6, B_4 = -1/30, ...).
_BERNOULLI_EVEN = (
    1.0,
    1.0 / 12.0,
    -1.0 / 720.0,
    1.0 / 30240.0,
    -1.0 / 1209600.0,
    1.0 / 47900160.0,
    -691.0 / 1307674368000.0,
    1.0 / 74724249600.0,
    -3617.0 / 510.0 / 20922789888000.0,
    43867.0 / 798.0 / 6402373705728000.0,
    -174611.0 / 330.0 / 2432902008176640000.0,
)
