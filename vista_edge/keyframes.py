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
# Share of the keyframe's points tracked first; relative margin of the early over-threshold decision.
_FIRST_SLICE = 0.3
_DECISION_MARGIN = 1.001


class Keyframer(Protocol):
    """Decides, frame by frame, which frames become keyframes."""

    def is_keyframe(self, frame_index: int, grey_u8: np.ndarray) -> bool: ...

    def take(self, grey_u8: np.ndarray) -> None:
        """`grey_u8` became a keyframe by another rule (a still camera's second keyframe)."""


class FlowKeyframer:
    """The official FlowTracker: LK from the keyframe's corners to the current 224 grey frame.

    LK tracks every point on its own, so `_moved` tracks them in slices and stops once the
    rule is decided: the official decisions at a fraction of the LK work on a moving camera.
    """

    def __init__(self, flow_thres: float) -> None:
        self.flow_thres = flow_thres
        self._keyframe_grey: np.ndarray | None = None
        self._keyframe_points: np.ndarray | None = None

    def is_keyframe(self, frame_index: int, grey_u8: np.ndarray) -> bool:
        points = self._keyframe_points
        if self._keyframe_grey is None or points is None or len(points) < MIN_TRACKED_POINTS:
            return self._new_keyframe(grey_u8)
        if self._moved(grey_u8, points):
            return self._new_keyframe(grey_u8)
        return False

    def take(self, grey_u8: np.ndarray) -> None:
        """Make `grey_u8` the keyframe the rule compares with (a keyframe chosen by another rule)."""
        self._new_keyframe(grey_u8)

    def _moved(self, grey_u8: np.ndarray, points: np.ndarray) -> bool:
        """The official test: fewer than 10 points tracked, or their mean displacement > flow_thres.

        Untracked points can only add displacements >= 0, so once the tracked ones sum to more
        than flow_thres times every point that may still count, the mean is over the threshold
        (the margin is far above float32 rounding). With every point tracked, the official mean
        over the whole arrays decides.
        """
        total = len(points)
        tracked_parts, status_parts = [], []
        done, good_count, displacement_sum = 0, 0, 0.0
        end = max(MIN_TRACKED_POINTS, int(total * _FIRST_SLICE))
        while done < total:
            end = min(end, total)
            tracked, status, _ = cv2.calcOpticalFlowPyrLK(self._keyframe_grey, grey_u8, points[done:end], None, **_LK)
            good = status.ravel() == 1
            good_count += int(np.count_nonzero(good))
            displacement_sum += float(_displacement(tracked[good], points[done:end][good]).sum(dtype=np.float64))
            tracked_parts.append(tracked)
            status_parts.append(status)
            done = end
            bound = _DECISION_MARGIN * self.flow_thres * (good_count + total - done)
            if good_count >= MIN_TRACKED_POINTS and displacement_sum > bound:
                return True
            end = done + _next_slice(displacement_sum, good_count, bound, total - done)
        good = np.concatenate(status_parts).ravel() == 1
        if np.count_nonzero(good) < MIN_TRACKED_POINTS:
            return True
        displacement = _displacement(np.concatenate(tracked_parts)[good], points[good])
        return float(np.mean(displacement)) > self.flow_thres

    def _new_keyframe(self, grey_u8: np.ndarray) -> bool:
        self._keyframe_grey = grey_u8
        self._keyframe_points = cv2.goodFeaturesToTrack(grey_u8, **_CORNERS)
        return True


def _displacement(tracked: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Per-point L2 displacement in float32, as the official computes it."""
    return np.linalg.norm(tracked - points, axis=-1)


def _next_slice(displacement_sum: float, good_count: int, bound: float, remaining: int) -> int:
    """Points to track next: enough to pass `bound` if they move as the mean so far (+15 %), else all the rest.

    Each LK call rebuilds both pyramids (the Python binding takes no prebuilt ones), so
    slices are few: 30 % first, then the estimate, which usually decides.
    """
    mean = displacement_sum / good_count if good_count else 0.0
    missing = max(0.0, bound - displacement_sum)
    if mean * remaining <= missing:
        return remaining
    return int(1.15 * missing / mean) + MIN_TRACKED_POINTS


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

    def take(self, grey_u8: np.ndarray) -> None:
        """Nothing to reset: stride keyframes are fixed frame indices, whatever else became one."""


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
