"""Starting the odometry from two frames alone: the essential matrix, or a homography.

Between a reference frame and the current one, a general scene under translation fits an
essential matrix; a planar scene, or a camera that only rotated, fits a homography better
(ORB-SLAM's model selection). Only a translation with enough parallax gives depth, so an
initialisation is accepted when the essential model wins, the recovered motion triangulates
enough points at `min_parallax_deg`, and they lie in front of both cameras; a two-view bundle
adjustment then refines RANSAC's minimal-sample model on every inlier. The map's scale is
arbitrary (median depth 1); anchors give it meaning later.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from runtime.tracking.bundle_adjustment import BundleParams, BundleProblem, bundle_adjust
from runtime.tracking.triangulation import TriangulationParams, triangulate


@dataclass(frozen=True)
class InitParams:
    min_matches: int = 40
    min_median_flow_px: float = 8.0  # below this the baseline is too short to try
    ransac_px: float = 1.5
    min_points: int = 40
    min_parallax_deg: float = 1.0
    homography_ratio: float = 0.45  # ORB-SLAM's R_H = S_H / (S_H + S_F) threshold


@dataclass(frozen=True)
class TwoViewStart:
    """The second camera (cam_T_world, the first is the identity), and the points it triangulated."""

    cam_T_world: np.ndarray
    good: np.ndarray  # (N,) matches that became points
    points: np.ndarray  # (N, 3) in the first camera's frame (meaningful where `good`)


def two_view_start(
    uv_a: np.ndarray, uv_b: np.ndarray, K: np.ndarray, params: InitParams = InitParams()
) -> TwoViewStart | None:
    """Relative pose and points from matches `uv_a` -> `uv_b` (N, 2), or None when they cannot give depth."""
    if len(uv_a) < params.min_matches:
        return None
    if np.median(np.linalg.norm(uv_b - uv_a, axis=1)) < params.min_median_flow_px:
        return None
    a, b = np.ascontiguousarray(uv_a, np.float64), np.ascontiguousarray(uv_b, np.float64)
    E, e_mask = cv2.findEssentialMat(a, b, K, method=cv2.RANSAC, prob=0.999, threshold=params.ransac_px)
    if E is None or E.shape != (3, 3):
        return None
    _, h_mask = cv2.findHomography(a, b, cv2.RANSAC, 2 * params.ransac_px)
    e_inliers = int(e_mask.sum())
    h_inliers = 0 if h_mask is None else int(h_mask.sum())
    if h_inliers / max(h_inliers + e_inliers, 1) > 1.0 - params.homography_ratio and h_inliers > 1.1 * e_inliers:
        return None  # rotation or a plane: no reliable depth yet
    _, R, t, pose_mask = cv2.recoverPose(E, a, b, K, mask=e_mask.copy())
    cam_T_world = np.stack([np.eye(4), np.eye(4)])
    cam_T_world[1, :3, :3], cam_T_world[1, :3, 3] = R, t.ravel()
    n = len(a)
    index = np.arange(n)
    result = triangulate(
        cam_T_world,
        K,
        np.concatenate([index, index]),
        np.repeat([0, 1], n),
        np.concatenate([a, b]),
        n,
        TriangulationParams(min_parallax_deg=params.min_parallax_deg, max_error_px=2 * params.ransac_px),
    )
    good = result.good & (pose_mask.ravel() > 0)
    if good.sum() < params.min_points:
        return None
    # RANSAC's model is fitted to a minimal sample: refine motion and points on every inlier
    m = int(good.sum())
    refined = bundle_adjust(
        BundleProblem(
            cam_T_world=cam_T_world,
            points=result.points[good],
            cam_index=np.repeat([0, 1], m),
            point_index=np.tile(np.arange(m), 2),
            pixels=np.concatenate([a[good], b[good]]),
            K=K,
            fixed=np.array([True, False]),
        ),
        BundleParams(iterations=5),
    )
    points = result.points.copy()
    points[good] = refined.points
    scale = 1.0 / float(np.median(points[good, 2]))  # the session's unit: median depth 1
    second = refined.cam_T_world[1].copy()
    second[:3, 3] *= scale
    return TwoViewStart(second, good, points * scale)
