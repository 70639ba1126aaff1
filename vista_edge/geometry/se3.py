"""SE(3): rigid transforms as (..., 4, 4) matrices [[R, t], [0, 1]], the Sim(3) matrices with s = 1.

Invariant: the top-left block is orthonormal with determinant +1; the last row is [0, 0, 0, 1].
DoF 6. Composition and the action on points are Sim(3)'s (`compose`, `act` are re-exported from
`sim3`); only the inverse differs: Rᵀ instead of (sR)⁻¹, so no scale is read (a cube root would
cost a rounding even at s = 1). Pure functions, vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np

from vista_edge.geometry.sim3 import act, compose, from_rotation_translation_scale

__all__ = ["act", "compose", "from_rotation_translation", "inverse"]


def from_rotation_translation(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """[[R, t], [0, 1]] from R (..., 3, 3) and t (..., 3)."""
    return from_rotation_translation_scale(R, t, 1.0)


def inverse(T: np.ndarray) -> np.ndarray:
    """[[Rᵀ, -Rᵀ t], [0, 1]] (b_T_a from a_T_b), computed in T's dtype."""
    T = np.asarray(T)
    R_inv = np.swapaxes(T[..., :3, :3], -1, -2)
    return from_rotation_translation(R_inv, (-R_inv @ T[..., :3, 3, None])[..., 0])
