"""Finding the camera again after a loss: ORB matches against the odometry's own keyframes.

LK needs a start near the answer; after a loss (motion blur, a fast turn) the displacement is
unknown. The newest keyframes keep their images and their observations that have points; on a
loss they are described with ORB at those pixels (only then: describing costs), the lost
frame's ORB features are matched to them (newest keyframe first, Lowe's ratio test), and
PnP + RANSAC solves the pose. The matched tracks come back under their old ids, so the map's
points are tracked again with no new triangulation.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from runtime.tracking.local_map import Keyframe, LocalMap
from runtime.tracking.pnp import PnpParams, solve_pnp

RATIO = 0.8
KEEP = 5  # keyframes remembered
NEAR_PX = 2.5  # an ORB corner this close to an observation takes its point


@dataclass(frozen=True)
class _Remembered:
    """A keyframe's image and its observations with points; described only when a loss needs it."""

    grey: np.ndarray
    uv: np.ndarray
    ids: np.ndarray
    points: np.ndarray


class Relocaliser:
    def __init__(self, features: int = 1000) -> None:
        self._orb = cv2.ORB_create(nfeatures=features, edgeThreshold=15, patchSize=15)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self._keyframes: deque[_Remembered] = deque(maxlen=KEEP)

    def remember(self, grey: np.ndarray, keyframe: Keyframe, local: LocalMap) -> None:
        """Keep a keyframe's image and its observations that have points (cheap: no ORB yet)."""
        has, row = local.lookup(keyframe.ids)
        if has.sum() >= 10:
            self._keyframes.append(_Remembered(grey, keyframe.uv[has], keyframe.ids[has], local.points[row[has]]))

    def _describe(self, kept: _Remembered) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """ORB features of a kept keyframe that lie on one of its observations with a point.

        (ids, points, descriptors). ORB's own corners, not the tracks' pixels: a descriptor
        matches another one only at the same kind of corner.
        """
        keypoints, descriptors = self._orb.detectAndCompute(kept.grey, None)
        if descriptors is None or not keypoints:
            return None
        uv = np.array([k.pt for k in keypoints], np.float32)
        distance = np.linalg.norm(kept.uv[None, :, :] - uv[:, None, :], axis=2)
        nearest = np.argmin(distance, axis=1)
        on_track = distance[np.arange(len(uv)), nearest] < NEAR_PX
        if on_track.sum() < 10:
            return None
        return kept.ids[nearest[on_track]], kept.points[nearest[on_track]], descriptors[on_track]

    def relocalise(
        self, grey: np.ndarray, K: np.ndarray, params: PnpParams
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(cam_T_world, track ids, pixels of the inlier matches) or None."""
        keypoints, descriptors = self._orb.detectAndCompute(grey, None)
        if descriptors is None or len(keypoints) < params.min_inliers:
            return None
        current = np.array([k.pt for k in keypoints], np.float32)
        for kept in reversed(self._keyframes):
            described = self._describe(kept)
            if described is None:
                continue
            ids, points, kept_descriptors = described
            pairs = self._matcher.knnMatch(kept_descriptors, descriptors, k=2)
            good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < RATIO * p[1].distance]
            if len(good) < params.min_inliers:
                continue
            query = np.array([m.queryIdx for m in good])
            train = np.array([m.trainIdx for m in good])
            solution = solve_pnp(points[query], current[train], K, None, params)
            if solution.found:
                inliers = solution.inliers
                found, unique = np.unique(ids[query][inliers], return_index=True)
                return solution.cam_T_world, found, current[train][inliers][unique]
        return None
