"""Raw pose-head outputs -> rigid 4x4 poses, exactly as the official pose head (OFFICIAL_FACTS §2).

The network predicts an unconstrained 9-vector; the official code reshapes it row-major
to 3x3, scales every row to unit length, and takes the closest proper rotation through
the SVD of the transpose with a reflection fix. ONNX has no SVD, so this step runs here,
shared by the export verification and the runtime.
"""

from __future__ import annotations

import numpy as np

from vista_edge.geometry import se3, so3

ROW_NORM_EPS = 1e-12


def rotation_from_rot9(rot9: np.ndarray) -> np.ndarray:
    """(..., 9) raw rotation -> (..., 3, 3) rotation matrix with det +1.

    Mn = rows of M scaled to unit norm; Mn^T = U S V^T; R = V diag(1, 1, det(V U^T)) U^T, which is
    the nearest rotation to Mn^T, transposed (`so3.project`). Computed in float64 whatever the input dtype.
    """
    matrix = np.asarray(rot9, dtype=np.float64).reshape(*np.shape(rot9)[:-1], 3, 3)
    norms = np.linalg.norm(matrix, axis=-1, keepdims=True)
    normalised = matrix / np.maximum(norms, ROW_NORM_EPS)
    return np.swapaxes(so3.project(np.swapaxes(normalised, -1, -2)), -1, -2)


def pose_from_outputs(rot9: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(..., 9) raw rotation and (..., 3) translation -> (..., 4, 4) float64 rigid pose [[R, t], [0, 1]]."""
    return se3.from_rotation_translation(rotation_from_rot9(rot9), translation)
