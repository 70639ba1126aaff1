"""Points from several views: a linear (DLT) solve per point, kept only where every view agrees.

All points are solved at once: each point's observations fill rows of a padded (P, 2V, 4)
system (rows of views that did not see it are zero), and one batched SVD gives every point's
homogeneous solution. A point is kept when its rays are `min_parallax_deg` apart (its depth is
measurable), it lies in front of every camera that saw it, and it reprojects within
`max_error_px` in every one of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.tracking.local_map import LocalMap
from runtime.tracking.pnp import project


@dataclass(frozen=True)
class TriangulationParams:
    min_parallax_deg: float = 1.5
    max_error_px: float = 2.0


@dataclass(frozen=True)
class Triangulated:
    """`points` (P, 3) world; `good` (P,) which passed every check; `parallax_deg` (P,)."""

    points: np.ndarray
    good: np.ndarray
    parallax_deg: np.ndarray


def triangulate(
    cam_T_world: np.ndarray,
    K: np.ndarray,
    point_row: np.ndarray,
    view: np.ndarray,
    uv: np.ndarray,
    n_points: int,
    params: TriangulationParams = TriangulationParams(),
) -> Triangulated:
    """Observation m sees point `point_row[m]` in camera `view[m]` (of `cam_T_world` (V, 4, 4)) at `uv[m]`."""
    P = K @ cam_T_world[:, :3, :]  # (V, 3, 4) projection matrices
    rows = np.zeros((n_points, 2 * len(cam_T_world), 4))
    Pm = P[view]
    rows[point_row, 2 * view] = uv[:, :1] * Pm[:, 2] - Pm[:, 0]
    rows[point_row, 2 * view + 1] = uv[:, 1:2] * Pm[:, 2] - Pm[:, 1]
    _, _, vt = np.linalg.svd(rows)
    homogeneous = vt[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        points = homogeneous[:, :3] / homogeneous[:, 3:4]
    finite = np.all(np.isfinite(points), axis=1)
    points = np.where(finite[:, None], points, 0.0)
    projected = np.zeros((len(uv), 2))
    depth = np.zeros(len(uv))
    for v in np.unique(view):  # cameras, not points: a handful
        mask = view == v
        projected[mask], depth[mask] = project(cam_T_world[v], points[point_row[mask]], K)
    error = np.linalg.norm(projected - uv, axis=1)
    bad_obs = ~(depth > 0) | ~(error < params.max_error_px)
    bad = np.bincount(point_row, weights=bad_obs.astype(float), minlength=n_points) > 0
    parallax = _parallax_deg(cam_T_world, point_row, view, points, n_points)
    good = finite & ~bad & (parallax >= params.min_parallax_deg)
    return Triangulated(points, good, parallax)


def triangulate_tracks(
    local: LocalMap, ids: np.ndarray, K: np.ndarray, params: TriangulationParams = TriangulationParams()
) -> LocalMap:
    """`local` with points for the tracks `ids` that two or more of its keyframes saw, where all views agree."""
    view, seen, uv = local.observations()
    wanted = np.isin(seen, ids)
    view, seen, uv = view[wanted], seen[wanted], uv[wanted]
    _, point_row, counts = np.unique(seen, return_inverse=True, return_counts=True)
    enough = counts[point_row] >= 2
    if not enough.any():
        return local
    unique, point_row = np.unique(seen[enough], return_inverse=True)
    poses = np.stack([kf.cam_T_world for kf in local.keyframes])
    result = triangulate(poses, K, point_row, view[enough], uv[enough], len(unique), params)
    return local.with_points(unique[result.good], result.points[result.good])


def _parallax_deg(
    cam_T_world: np.ndarray, point_row: np.ndarray, view: np.ndarray, points: np.ndarray, n_points: int
) -> np.ndarray:
    """The widest angle between two of a point's rays, approximated by each ray against their mean."""
    centres = -np.einsum("vji,vj->vi", cam_T_world[:, :3, :3], cam_T_world[:, :3, 3])
    rays = points[point_row] - centres[view]
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-12)
    mean = np.zeros((n_points, 3))
    np.add.at(mean, point_row, rays)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-12)
    angle = np.degrees(np.arccos(np.clip(np.sum(rays * mean[point_row], axis=1), -1.0, 1.0)))
    widest = np.zeros(n_points)
    np.maximum.at(widest, point_row, angle)
    return 2.0 * widest
