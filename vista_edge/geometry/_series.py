"""Scalar coefficient functions of SO(3) and Sim(3) with their small-argument branches.

Shared by `so3.py` and `sim3.py` (the role of Sophus' `sim_details.hpp`). Every function is
elementwise on arrays of any shape and branch-free (`np.where` with safe denominators), so
batches never loop in Python.
"""

from __future__ import annotations

import numpy as np

#: Below this angle (rad) the SO(3) coefficients switch to their Taylor series (4 terms kept,
#: truncation < 1e-21, while the closed forms would lose ~1e-10 to cancellation).
SMALL_ANGLE = 1e-2

#: Below this |sigma + i*theta| the Sim(3) W coefficients use their power series (no cancellation).
SMALL_SIM = 1.0

_SIM_SERIES_TERMS = 22  # |z| < 1: the n-th term is below 1/(n+1)! < 1e-21 at n = 22


def _safe(x: np.ndarray, small: np.ndarray) -> np.ndarray:
    """`x` with the entries the closed form must not see replaced by 1 (their result is discarded)."""
    return np.where(small, 1.0, x)


def sin_over_theta(theta: np.ndarray) -> np.ndarray:
    """sin(θ)/θ."""
    small = theta < SMALL_ANGLE
    t = _safe(theta, small)
    t2 = theta * theta
    series = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0))
    return np.where(small, series, np.sin(t) / t)


def one_minus_cos_over_theta2(theta: np.ndarray) -> np.ndarray:
    """(1 - cos θ)/θ², the Ω coefficient of the SO(3) left Jacobian."""
    small = theta < SMALL_ANGLE
    t = _safe(theta, small)
    t2 = theta * theta
    series = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0))
    return np.where(small, series, (1.0 - np.cos(t)) / (t * t))


def theta_minus_sin_over_theta3(theta: np.ndarray) -> np.ndarray:
    """(θ - sin θ)/θ³, the Ω² coefficient of the SO(3) left Jacobian."""
    small = theta < SMALL_ANGLE
    t = _safe(theta, small)
    t2 = theta * theta
    series = 1.0 / 6.0 - t2 / 120.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0))
    return np.where(small, series, (t - np.sin(t)) / (t * t * t))


def so3_jacobian_inverse_coefficient(theta: np.ndarray) -> np.ndarray:
    """1/θ² - (1 + cos θ)/(2 θ sin θ), the Ω² coefficient of the inverse SO(3) Jacobians.

    Singular at θ = π (the cut locus of log), like the Jacobian it belongs to.
    """
    small = theta < SMALL_ANGLE
    t = _safe(theta, small)
    t2 = theta * theta
    series = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2 * t2 * t2 / 1209600.0
    return np.where(small, series, 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))


#: Arguments |z| below this get their own, shorter W series (most residuals of a converging graph).
_TINY_SIM = 0.1


def sim3_w_coefficients(theta: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of W(φ, σ) = A·I + B·Ω + C·Ω² = ∫₀¹ e^{σs} R(sφ) ds (Sophus `calcW`).

    With z = σ + iθ: A = (e^σ - 1)/σ, B = Im φ₁(z)/θ, C = (A - Re φ₁(z))/θ², φ₁(z) = (e^z - 1)/z.
    Arguments are split by |z| (tiny, below SMALL_SIM, above) and each part runs only its own
    formula: a short power series, a longer one, or the closed forms.
    """
    theta, sigma = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(sigma, dtype=float))
    r2 = theta * theta + sigma * sigma
    tiny = r2 < _TINY_SIM * _TINY_SIM
    series = ~tiny & (r2 < SMALL_SIM * SMALL_SIM)
    closed = r2 >= SMALL_SIM * SMALL_SIM
    parts = [
        (mask, formula) for mask, formula in ((tiny, _w_series), (series, _w_series), (closed, _w_closed)) if mask.any()
    ]
    if len(parts) == 1:
        return parts[0][1](theta, sigma)
    out = tuple(np.empty(theta.shape) for _ in range(3))
    for mask, formula in parts:
        for target, values in zip(out, formula(theta[mask], sigma[mask]), strict=True):
            target[mask] = values
    return out


def _w_series(theta: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) for |z| < 1 from the power series of φ₁ through the exact recurrences
    z^n = p_n + iθ q_n, σ^n - p_n = θ² u_n (no cancellation at any small θ or σ):
    A = Σ σ^n/(n+1)!, B = Σ q_n/(n+1)!, C = Σ u_n/(n+1)!, as many terms as the largest |z| needs."""
    t2 = theta * theta
    p = np.ones_like(theta)
    q = np.zeros_like(p)
    u = np.zeros_like(p)
    sig_n = np.ones_like(p)
    a_s, b_s, c_s = np.zeros_like(p), np.zeros_like(p), np.zeros_like(p)
    # Terms needed for the largest |z|: |z|^n/(n+1)! < 1e-17.
    radius = float(np.sqrt(np.max(t2 + sigma * sigma, initial=0.0)))
    terms, bound = 1, 1.0
    while terms < _SIM_SERIES_TERMS and bound > 1e-17:
        terms += 1
        bound *= radius / (terms + 1)
    factorial = 1.0
    for n in range(terms):
        factorial *= n + 1
        a_s = a_s + sig_n / factorial
        b_s = b_s + q / factorial
        c_s = c_s + u / factorial
        p, q, u = sigma * p - t2 * q, p + sigma * q, sigma * u + q
        sig_n = sig_n * sigma
    return a_s, b_s, c_s


def _w_closed(theta: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) for |z| >= 1 from the closed forms, with the θ → 0 limits in σ where θ vanishes."""
    t2 = theta * theta
    tiny_sigma = np.abs(sigma) < 1e-12
    s = _safe(sigma, tiny_sigma)
    a_c = np.where(tiny_sigma, 1.0, np.expm1(s) / s)
    tiny_theta = theta < 1e-8
    th = _safe(theta, tiny_theta)
    r2 = t2 + sigma * sigma
    es = np.exp(sigma)
    im_phi1 = (es * (sigma * np.sin(th) - th * np.cos(th)) + th) / r2
    re_phi1 = (es * (sigma * np.cos(th) + th * np.sin(th)) - sigma) / r2
    b_general = im_phi1 / th
    c_general = (a_c - re_phi1) / (th * th)
    # θ -> 0 with |σ| >= 1: B0 = ∫ s e^{σs} ds, C0 = ∫ s²/2 e^{σs} ds.
    b_zero = ((s - 1.0) * es + 1.0) / (s * s)
    c_zero = (es * (s * s - 2.0 * s + 2.0) - 2.0) / (2.0 * s * s * s)
    return a_c, np.where(tiny_theta, b_zero, b_general), np.where(tiny_theta, c_zero, c_general)


def phi1_and_exp(M: np.ndarray, terms: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """φ₁(M) = Σ Mⁿ/(n+1)! and e^M for a batch of square matrices (..., k, k).

    Scaling and doubling: the series runs on M/2^j with ‖M/2^j‖∞ ≤ 1/2 (truncation < 1e-17), then
    φ₁(2X) = ½(I + e^X) φ₁(X) and e^{2X} = (e^X)² restore the argument. Used for the Sim(3)
    Jacobians, which have no compact closed form.
    """
    k = M.shape[-1]
    eye = np.eye(k)
    norm = float(np.max(np.abs(M).sum(axis=-1), initial=0.0))
    doublings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M / (2.0**doublings)
    P = np.broadcast_to(eye, M.shape).copy()
    for n in range(terms, 0, -1):
        P = eye + (X @ P) / (n + 1)
    E = eye + X @ P
    for _ in range(doublings):
        P = 0.5 * (P + E @ P)
        E = E @ E
    return P, E
