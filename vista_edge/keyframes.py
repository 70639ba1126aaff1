"""Keyframe selection as the official run.py + flow_tracker.py (OFFICIAL_FACTS §6).

`flow`: a frame is a keyframe when the mean Lucas–Kanade displacement of the last
keyframe's corners exceeds `flow_thres` pixels (or tracking is lost). `stride`: frames
1, 1+stride, 1+2·stride, …, or `max_view_num` frames evenly spaced when that is too many.
`flow_stride` is `flow` that the caller restarts in `stride` mode once it yields more than
`max_view_num` keyframes (the whole sequence is replayed, so it lives in the driver).
"""

from __future__ import annotations

from typing import Protocol

import cv2
import numpy as np

# Official goodFeaturesToTrack / calcOpticalFlowPyrLK parameters.
_CORNERS = {"maxCorners": 1000, "qualityLevel": 0.01, "minDistance": 8, "blockSize": 7}
_LK = {
    "winSize": (21, 21),
    "maxLevel": 3,
    "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
}
MIN_TRACKED_POINTS = 10


class Keyframer(Protocol):
    """Decides, frame by frame, which frames become keyframes."""

    def is_keyframe(self, frame_index: int, grey_u8: np.ndarray) -> bool: ...


class FlowKeyframer:
    """The official FlowTracker: LK from the keyframe's corners to the current 224 grey frame."""

    def __init__(self, flow_thres: float) -> None:
        self.flow_thres = flow_thres
        self._keyframe_grey: np.ndarray | None = None
        self._keyframe_points: np.ndarray | None = None

    def is_keyframe(self, frame_index: int, grey_u8: np.ndarray) -> bool:
        points = self._keyframe_points
        if self._keyframe_grey is None or points is None or len(points) < MIN_TRACKED_POINTS:
            return self._new_keyframe(grey_u8)
        tracked, status, _ = cv2.calcOpticalFlowPyrLK(self._keyframe_grey, grey_u8, points, None, **_LK)
        good = status.ravel() == 1
        if np.count_nonzero(good) < MIN_TRACKED_POINTS:
            return self._new_keyframe(grey_u8)
        displacement = np.linalg.norm(tracked[good] - points[good], axis=-1)
        if float(np.mean(displacement)) > self.flow_thres:
            return self._new_keyframe(grey_u8)
        return False

    def _new_keyframe(self, grey_u8: np.ndarray) -> bool:
        self._keyframe_grey = grey_u8
        self._keyframe_points = cv2.goodFeaturesToTrack(grey_u8, **_CORNERS)
        return True


class StrideKeyframer:
    """Keyframes at fixed frame indices; the official skips frame 0 (frames 1, 1+stride, …)."""

    def __init__(self, stride: int, total_frames: int | None = None, max_view_num: int | None = None) -> None:
        self._indices: frozenset[int] | None = None
        self.stride = stride
        if total_frames is not None:
            self._indices = frozenset(stride_keyframe_indices(total_frames, stride, max_view_num))

    def is_keyframe(self, frame_index: int, grey_u8: np.ndarray) -> bool:
        if self._indices is not None:
            return frame_index in self._indices
        return frame_index >= 1 and (frame_index - 1) % self.stride == 0


def stride_keyframe_indices(total_frames: int, stride: int, max_view_num: int | None = None) -> list[int]:
    """The official stride indices; more than `max_view_num` -> that many, evenly spaced over [0, last]."""
    indices = list(range(1, total_frames, stride))
    if max_view_num is not None and len(indices) > max_view_num:
        indices = [int(i) for i in _torch_linspace_float32(total_frames - 1, max_view_num).astype(np.int64)]
    return indices


def _torch_linspace_float32(end: float, steps: int) -> np.ndarray:
    """torch.linspace(0, end, steps) as float32: the first half counts up from 0, the second down from end.

    The official indices are `.long()` of these values; a float64 linspace truncates some differently.
    """
    step = np.float32(end) / np.float32(steps - 1)
    i = np.arange(steps)
    up = i.astype(np.float32) * step
    down = np.float32(end) - (steps - 1 - i).astype(np.float32) * step
    return np.where(i < steps // 2, up, down).astype(np.float32)
