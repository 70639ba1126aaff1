"""Relocalisation against a keyframe: ORB matches between its view and the current one.

LK needs a good start; after a loss, or when a keyframe arrives long after it was captured,
the displacement can be tens of pixels. ORB descriptors (OpenCV defaults, as the official
loop detector uses on the same 224 grey views) matched with a ratio test find the keyframe's
confident 3D points in the current view whatever the displacement; PnP then does the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vista_edge.frontend import IMAGE_SIZE

RATIO = 0.8  # Lowe's ratio test


@dataclass(frozen=True)
class Matches:
    """Pixels in the current view (N, 2) float32 of keyframe pixels (N, 2) with valid depth."""

    current_uv: np.ndarray
    keyframe_uv: np.ndarray


class OrbMatcher:
    def __init__(self, features: int = 800) -> None:
        self._orb = cv2.ORB_create(nfeatures=features, edgeThreshold=15, patchSize=15)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def _describe(self, grey: np.ndarray, mask: np.ndarray | None = None) -> tuple[list, np.ndarray | None]:
        return self._orb.detectAndCompute(grey, mask)

    def match(self, keyframe_grey: np.ndarray, valid: np.ndarray, grey: np.ndarray) -> Matches:
        """Ratio-tested matches from keyframe features on `valid` pixels to the current view."""
        empty = Matches(np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32))
        kf_points, kf_desc = self._describe(keyframe_grey, valid.astype(np.uint8) * 255)
        cur_points, cur_desc = self._describe(grey)
        if kf_desc is None or cur_desc is None or len(kf_points) < 2 or len(cur_points) < 2:
            return empty
        pairs = self._matcher.knnMatch(kf_desc, cur_desc, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < RATIO * p[1].distance]
        if not good:
            return empty
        keyframe_uv = np.array([kf_points[m.queryIdx].pt for m in good], np.float32)
        current_uv = np.array([cur_points[m.trainIdx].pt for m in good], np.float32)
        inside = np.all((current_uv >= 0) & (current_uv <= IMAGE_SIZE - 1), axis=1)
        return Matches(current_uv[inside], keyframe_uv[inside])
