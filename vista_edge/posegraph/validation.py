"""Checks of user input to the pose graph: each failure is one GraphError naming the fix."""

from __future__ import annotations

import numpy as np

from vista_edge.errors import GraphError

#: Tolerance on orthonormality of rotations (float32 network output is ~1e-7 off).
ORTHONORMAL_TOL = 1e-5


def _matrix4(name: str, value: object) -> np.ndarray:
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GraphError(f"{name} must be a 4x4 numeric matrix, got {type(value).__name__}") from None
    if M.shape != (4, 4):
        raise GraphError(f"{name} must be a 4x4 matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise GraphError(f"{name} contains NaN or inf: pass a finite matrix")
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise GraphError(f"{name} must have last row [0, 0, 0, 1], got {M[3].tolist()}")
    return M


def similarity(name: str, value: object) -> np.ndarray:
    """A 4x4 [[sR, t], [0, 1]] with s > 0 and R a rotation."""
    M = _matrix4(name, value)
    sR = M[:3, :3]
    det = np.linalg.det(sR)
    if not det > 0:
        raise GraphError(
            f"{name} has det(sR) = {det:.3g} <= 0: pass a proper similarity (positive scale, no reflection)"
        )
    s2 = det ** (2.0 / 3.0)
    if not np.allclose(sR.T @ sR / s2, np.eye(3), atol=ORTHONORMAL_TOL):
        raise GraphError(f"{name} top-left block is not s·R with R orthonormal: re-orthonormalise it (e.g. via SVD)")
    return M


def rigid(name: str, value: object) -> np.ndarray:
    """A 4x4 SE(3) transform [[R, t], [0, 1]]."""
    M = similarity(name, value)
    s = np.cbrt(np.linalg.det(M[:3, :3]))
    if abs(s - 1.0) > ORTHONORMAL_TOL:
        raise GraphError(f"{name} must be rigid (scale 1), got scale {s:.6g}: use add_scale_edge for scale")
    return M


def positive(name: str, value: object) -> float:
    """A finite number > 0 (confidence, scale)."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise GraphError(f"{name} must be a number, got {type(value).__name__}") from None
    if not (np.isfinite(x) and x > 0):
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
