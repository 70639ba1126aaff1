"""The information of a relative pose b_T_a from a bundle adjustment, for an odometry edge in the pose graph.

Tangents follow `bundle_adjustment`: (rho, phi), translation first, as a LEFT perturbation,
T_true = Exp(ε) · T. A window must have a fixed gauge (two poses, or one plus depth priors) and
a baseline; with a free scale, or a rotation-only window, the information is singular and
`relative_information` says so.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from runtime.tracking.bundle_problem import BundleInputError, BundleResult
from vista_edge.geometry import se3, so3

_GAUGE_RCOND = 1e-12  # a marginalised block this ill-conditioned means a free gauge or scale


def _adjoint(T: np.ndarray) -> np.ndarray:
    """Ad(T) for tangent (rho, phi): T Exp(ξ) T⁻¹ = Exp(Ad(T) ξ), Ad = [[R, [t]× R], [0, R]]."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = R
    out[:3, 3:] = so3.hat(t) @ R
    return out


def _marginal(information: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The information of the `keep` coordinates with the others marginalised (their Schur complement)."""
    drop = np.setdiff1d(np.arange(len(information)), keep)
    A = information[np.ix_(keep, keep)]
    if len(drop) == 0:
        return A
    B, C = information[np.ix_(keep, drop)], information[np.ix_(drop, drop)]
    return A - B @ scipy.linalg.cho_solve(scipy.linalg.cho_factor(C), B.T)


def relative_information(result: BundleResult, a: int, b: int) -> np.ndarray:
    """The 6x6 information of b_T_a = b_T_world · a_T_world⁻¹, tangent (rho, phi) on its left.

    Laplace approximation at the solution: the cameras' joint Gaussian has information
    `result.camera_information` (points and the other cameras marginalised exactly in that linear
    model, IRLS weights frozen); the relative pose's error is ε = δ_b - Ad(b_T_a) δ_a to first order,
    and its information is that of ε with δ_a marginalised. A fixed pose has δ = 0.
    """
    count = len(result.fixed)
    if not (0 <= a < count and 0 <= b < count) or a == b:
        raise BundleInputError(f"cameras ({a}, {b}) are not two distinct indices in 0..{count - 1}")
    if result.fixed[a] and result.fixed[b]:
        raise BundleInputError(f"cameras {a} and {b} are both fixed: their relative pose has no uncertainty")
    b_T_a = result.cam_T_world[b] @ se3.inverse(result.cam_T_world[a])
    free = np.flatnonzero(~result.fixed)
    index = (6 * free[:, None] + np.arange(6)).ravel()
    info = result.camera_information[np.ix_(index, index)]
    eigen = np.linalg.eigvalsh(info)
    if not eigen[0] > _GAUGE_RCOND * eigen[-1]:
        raise BundleInputError(
            "the window's camera information is singular (a free gauge or scale, or no baseline):"
            " fix two poses apart or give depth priors"
        )
    slot = {int(c): i for i, c in enumerate(free)}
    block = [np.arange(6 * slot[c], 6 * slot[c] + 6) for c in (a, b) if c in slot]
    joint = _marginal(info, np.concatenate(block))
    Ad = _adjoint(b_T_a)
    if result.fixed[a]:
        out = joint  # ε = δ_b
    elif result.fixed[b]:
        Ad_inverse = np.linalg.inv(Ad)  # ε = -Ad δ_a
        out = Ad_inverse.T @ joint @ Ad_inverse
    else:
        # (δ_a, δ_b) = T (δ_a, ε) with δ_b = ε + Ad δ_a; marginalise δ_a.
        T = np.eye(12)
        T[6:, :6] = Ad
        out = _marginal(T.T @ joint @ T, np.arange(6, 12))
    return 0.5 * (out + out.T)
