"""Metric scale: metres per SLAM world unit, from stereo depth, a rangefinder, or the user.

A monocular network's depth has no unit; a flight controller's EKF needs metres. Each
keyframe gives one robust ratio (median over confident pixels where both depths are
valid); the scale is the median of the recent ratios, so one bad keyframe does not move
it. A settled scale that drifts by more than `reset_change` is re-published with a
`reset_counter` increment (the caller asks `take_reset()`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

MIN_PIXELS = 200
RANGE_WINDOW = 8  # 224 view pixels around the image centre a downward rangefinder sees


@dataclass(frozen=True)
class ScaleParams:
    window: int = 9
    min_keyframes: int = 1
    reset_change: float = 0.05
    conf_quantile: float = 0.5
    min_depth_m: float = 0.2
    max_depth_m: float = 20.0


def stereo_ratio(
    metric_depth: np.ndarray, slam_depth: np.ndarray, conf: np.ndarray, params: ScaleParams
) -> float | None:
    """Median of metric / SLAM depth on the confident half of the pixels with both valid; None if too few."""
    valid = (
        np.isfinite(metric_depth)
        & (metric_depth > params.min_depth_m)
        & (metric_depth < params.max_depth_m)
        & np.isfinite(slam_depth)
        & (slam_depth > 0)
    )
    if valid.sum() < MIN_PIXELS:
        return None
    confident = valid & (conf >= np.quantile(conf[valid], params.conf_quantile))
    if confident.sum() < MIN_PIXELS:
        return None
    return float(np.median(metric_depth[confident] / slam_depth[confident]))


def range_ratio(range_m: float, slam_depth: np.ndarray) -> float | None:
    """A downward rangefinder's distance over the SLAM depth at the centre of a downward camera."""
    centre = slam_depth.shape[0] // 2
    patch = slam_depth[centre - RANGE_WINDOW : centre + RANGE_WINDOW, centre - RANGE_WINDOW : centre + RANGE_WINDOW]
    patch = patch[np.isfinite(patch) & (patch > 0)]
    if patch.size == 0 or range_m <= 0:
        return None
    return float(range_m / np.median(patch))


class MetricScale:
    """The current metres-per-unit; `fixed` (from --scale or 1.0 unscaled) never changes."""

    def __init__(self, fixed: float | None = None, params: ScaleParams | None = None) -> None:
        self.params = params or ScaleParams()
        self._fixed = fixed
        self._ratios: deque[float] = deque(maxlen=self.params.window)
        self._published: float | None = fixed
        self._reset_pending = False

    @property
    def value(self) -> float | None:
        """Metres per SLAM world unit, None until a measured scale has settled."""
        return self._published

    def add_ratio(self, ratio: float | None) -> None:
        """One keyframe's measurement (ignored when the scale is fixed)."""
        if self._fixed is not None or ratio is None or not np.isfinite(ratio) or ratio <= 0:
            return
        self._ratios.append(ratio)
        if len(self._ratios) < self.params.min_keyframes:
            return
        estimate = float(np.median(self._ratios))
        if self._published is None:
            self._published = estimate
        elif abs(estimate / self._published - 1.0) > self.params.reset_change:
            self._published = estimate
            self._reset_pending = True

    def take_reset(self) -> bool:
        """True once after the published scale was re-estimated (the stream must reset)."""
        pending, self._reset_pending = self._reset_pending, False
        return pending


def depth_to_view(depth_m: np.ndarray) -> np.ndarray:
    """A depth map aligned to the raw frame -> the 224 network view's geometry (nearest, no mixing)."""
    import cv2

    from vista_edge.frontend import IMAGE_SIZE
    from vista_edge.preprocess import EDGE_TRIM

    height, width = depth_m.shape
    trimmed = depth_m[EDGE_TRIM : height - EDGE_TRIM, EDGE_TRIM : width - EDGE_TRIM]
    trimmed_h, trimmed_w = trimmed.shape
    scale = max(IMAGE_SIZE / trimmed_w, IMAGE_SIZE / trimmed_h) + 1e-8
    new_w, new_h = int(trimmed_w * scale), int(trimmed_h * scale)
    resized = cv2.resize(trimmed.astype(np.float32), (new_w, new_h), interpolation=cv2.INTER_NEAREST)
    left, top = int(np.round(new_w / 2 - IMAGE_SIZE / 2)), int(np.round(new_h / 2 - IMAGE_SIZE / 2))
    return resized[top : top + IMAGE_SIZE, left : left + IMAGE_SIZE]
