"""Checks of user input to the pose graph: each failure is one GraphError naming the fix."""

from __future__ import annotations

import numpy as np

from vista_edge.errors import GraphError

#: Tolerance on orthonormality of rotations (float32 network output is ~1e-7 off).
ORTHONORMAL_TOL = 1e-5


def _matrix4(name: str, value: object) -> np.ndarray:
    """A float copy of a finite 4x4 with last row [0, 0, 0, 1] (scalar checks only: this runs per node)."""
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GraphError(f"{name} must be a 4x4 numeric matrix, got {type(value).__name__}") from None
    if M.shape != (4, 4):
        raise GraphError(f"{name} must be a 4x4 matrix, got shape {M.shape}")
    if not np.isfinite(M.sum()):
        raise GraphError(f"{name} contains NaN or inf: pass a finite matrix")
    x, y, z, w = M[3].tolist()
    if abs(x) + abs(y) + abs(z) + abs(w - 1.0) > 1e-9:
        raise GraphError(f"{name} must have last row [0, 0, 0, 1], got {[x, y, z, w]}")
    return M


def _checked_scale(name: str, M: np.ndarray) -> float:
    """s of M = [[sR, t], [0, 1]], after checking s > 0 and R a rotation: (sR)ᵀ(sR) = s²I, det(sR) > 0.

    Plain float arithmetic on the nine entries: NumPy calls on 3x3 blocks cost more than the math.
    """
    (a, b, c), (d, e, f), (g, h, i) = M[:3, :3].tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if not det > 0:
        raise GraphError(
            f"{name} has det(sR) = {det:.3g} <= 0: pass a proper similarity (positive scale, no reflection)"
        )
    s2 = det ** (2.0 / 3.0)
    off_orthonormal = max(
        abs(a * a + d * d + g * g - s2),
        abs(b * b + e * e + h * h - s2),
        abs(c * c + f * f + i * i - s2),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
    )
    if off_orthonormal > ORTHONORMAL_TOL * s2:
        raise GraphError(f"{name} top-left block is not s·R with R orthonormal: re-orthonormalise it (e.g. via SVD)")
    return s2**0.5


def similarity(name: str, value: object) -> np.ndarray:
    """A 4x4 [[sR, t], [0, 1]] with s > 0 and R a rotation."""
    M = _matrix4(name, value)
    _checked_scale(name, M)
    return M


def rigid(name: str, value: object) -> np.ndarray:
    """A 4x4 SE(3) transform [[R, t], [0, 1]]."""
    M = _matrix4(name, value)
    s = _checked_scale(name, M)
    if abs(s - 1.0) > ORTHONORMAL_TOL:
        raise GraphError(f"{name} must be rigid (scale 1), got scale {s:.6g}: use add_scale_edge for scale")
    return M


def positive(name: str, value: object) -> float:
    """A finite number > 0 (confidence, scale)."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise GraphError(f"{name} must be a number, got {type(value).__name__}") from None
    if not (x > 0 and x < np.inf):
        raise GraphError(f"{name} = {x} must be finite and > 0")
    return x


def node_id(name: str, value: object, num_nodes: int) -> int:
    """An existing node id."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise GraphError(f"{name} must be an integer node id, got {type(value).__name__}")
    if not 0 <= int(value) < num_nodes:
        raise GraphError(f"{name} = {value} is not a node of this graph (ids 0..{num_nodes - 1}): add_node first")
    return int(value)


def view_id(value: object) -> int:
    """A non-negative integer view (keyframe) id."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < 0:
        raise GraphError(f"view must be a non-negative integer, got {value!r}")
    return int(value)


def information(value: object, scale_information: float | None = None) -> np.ndarray:
    """A 7x7 symmetric positive-definite information matrix (or 6x6 plus the scale's, block diagonal)."""
    try:
        omega = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GraphError(f"information must be a numeric matrix, got {type(value).__name__}") from None
    if omega.shape == (6, 6):
        if scale_information is None:
            raise GraphError("a 6x6 information needs scale_information (the log-scale's): pass both, or a 7x7")
        full = np.zeros((7, 7))
        full[:6, :6] = omega
        full[6, 6] = positive("scale_information", scale_information)
        omega = full
    elif omega.shape != (7, 7):
        raise GraphError(f"information must be 7x7 (rho, phi, sigma) or 6x6 (rho, phi), got shape {omega.shape}")
    elif scale_information is not None:
        raise GraphError("scale_information goes with a 6x6 information only: a 7x7 already holds it")
    if not np.isfinite(omega).all():
        raise GraphError("information contains NaN or inf: pass a finite matrix")
    if not np.allclose(omega, omega.T, rtol=1e-9, atol=1e-12 * np.abs(omega).max()):
        raise GraphError("information must be symmetric: pass (Ω + Ωᵀ)/2")
    if np.linalg.eigvalsh(omega)[0] <= 0:
        raise GraphError("information must be positive definite: every direction needs some weight")
    return omega
