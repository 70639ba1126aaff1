"""ORB features exactly as the official loop detector extracts them (OpenCV defaults on the 224 grey view)."""

from __future__ import annotations

import cv2
import numpy as np

DESCRIPTOR_BYTES = 32  # ORB: 256 binary tests


def orb_descriptors(grey_u8: np.ndarray, extractor: cv2.ORB | None = None) -> np.ndarray:
    """(M, 32) uint8 ORB descriptors of a 2-D uint8 image; (0, 32) when no keypoint is found.

    `cv2.ORB_create()` defaults: 500 features, scale 1.2, 8 levels, edge/patch 31, FAST 20, Harris score.
    """
    if grey_u8.ndim != 2 or grey_u8.dtype != np.uint8:
        raise ValueError(f"ORB needs a 2-D uint8 grey image, got {grey_u8.dtype} {grey_u8.shape}")
    orb = cv2.ORB_create() if extractor is None else extractor
    _, descriptors = orb.detectAndCompute(grey_u8, None)
    if descriptors is None:
        return np.zeros((0, DESCRIPTOR_BYTES), dtype=np.uint8)
    return descriptors
