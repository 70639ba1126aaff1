"""A pose for every frame: LK tracks of the latest keyframe's corners, PnP + RANSAC on its depth.

ViSTA-SLAM only estimates keyframes; a flight controller needs a pose every frame. The
keyframe's confident corners are lifted to 3D with its depth and the pass's estimated
intrinsics, tracked frame to frame with pyramidal LK (forward-backward checked) on the
224 x 224 grey view, and the current camera is solved with PnP + RANSAC against them.
Too few inliers is reported as a loss, never papered over.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from runtime.live.frames import invert_rigid, rigid
from runtime.live.relocalise import OrbMatcher
from vista_edge.frontend import IMAGE_SIZE
from vista_edge.geometry import so3

MAX_EXTRAPOLATION = 20.0  # frames' worth of constant-velocity prediction after a stall
MIN_IN_FRONT = 0.9  # fraction of PnP inliers that must lie in front of the camera


@dataclass(frozen=True)
class KeyframeTarget:
    """What tracking needs of one keyframe.

    `grey` (224, 224) uint8 network view; `depth` (224, 224) z-depth in SLAM world units;
    `conf` (224, 224) >= 1; `K` (3, 3) of the 224 view; `world_T_cam` SE(3) in world units.
    """

    keyframe_id: int
    grey: np.ndarray
    depth: np.ndarray
    conf: np.ndarray
    K: np.ndarray
    world_T_cam: np.ndarray
    capture_ns: int

    def __post_init__(self) -> None:
        size = (IMAGE_SIZE, IMAGE_SIZE)
        if self.grey.shape != size or self.grey.dtype != np.uint8:
            raise ValueError(f"KeyframeTarget.grey must be {size} uint8, got {self.grey.shape} {self.grey.dtype}")
        if self.depth.shape != size or self.conf.shape != size:
            raise ValueError(f"KeyframeTarget depth and conf must be {size}")
        if self.K.shape != (3, 3) or self.world_T_cam.shape != (4, 4):
            raise ValueError("KeyframeTarget needs a (3, 3) K and a (4, 4) world_T_cam")


@dataclass(frozen=True)
class TrackerParams:
    max_corners: int = 500
    min_corner_distance: int = 6
    quality_level: float = 0.005
    conf_quantile: float = 0.3  # corners on the least confident 30 % of the pointmap are not used
    lk_window: int = 21
    lk_levels: int = 3
    forward_backward_px: float = 1.5
    ransac_reprojection_px: float = 2.0
    ransac_iterations: int = 100
    min_inliers: int = 15
    min_inlier_ratio: float = 0.3
    good_inliers: int = 120  # quality saturates here


@dataclass(frozen=True)
class TrackResult:
    """One frame's tracking outcome; `world_T_cam` (SE(3), world units) is None when lost.

    `reprojection_px` is the inliers' RMS error, `median_depth` their depth in world units,
    `mean_conf` the keyframe confidence at the inliers — inputs of the pose covariance.
    """

    keyframe_id: int
    world_T_cam: np.ndarray | None
    tracked: int
    inliers: int
    quality: int
    reprojection_px: float
    median_depth: float
    mean_conf: float
    focal_px: float

    @property
    def lost(self) -> bool:
        return self.world_T_cam is None


def _corners_with_depth(target: KeyframeTarget, params: TrackerParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keyframe corners (N, 2) on confident, valid depth, their 3D points (N, 3) and confidences (N,)."""
    mask = _valid_mask(target, params).astype(np.uint8) * 255
    if not mask.any():
        return np.zeros((0, 2), np.float32), np.zeros((0, 3)), np.zeros(0)
    corners = cv2.goodFeaturesToTrack(
        target.grey,
        maxCorners=params.max_corners,
        qualityLevel=params.quality_level,
        minDistance=params.min_corner_distance,
        mask=mask,
        blockSize=7,
    )
    if corners is None:
        return np.zeros((0, 2), np.float32), np.zeros((0, 3)), np.zeros(0)
    uv = corners.reshape(-1, 2).astype(np.float32)
    keep = mask[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)] > 0
    points, conf = _lift(target, uv[keep])
    return uv[keep], points, conf


def _valid_mask(target: KeyframeTarget, params: TrackerParams) -> np.ndarray:
    """Pixels with valid depth and confidence above the `conf_quantile` of the valid ones."""
    valid = np.isfinite(target.depth) & (target.depth > 0) & np.isfinite(target.conf)
    if not valid.any():
        return valid
    return valid & (target.conf >= np.quantile(target.conf[valid], params.conf_quantile))


def _lift(target: KeyframeTarget, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe pixels (N, 2) -> 3D points (N, 3) in its camera frame and their confidences (N,)."""
    cols, rows = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    z = target.depth[rows, cols].astype(np.float64)
    fx, fy, cx, cy = target.K[0, 0], target.K[1, 1], target.K[0, 2], target.K[1, 2]
    # The depth belongs to integer pixel indices (the pass's convention), so lift those.
    points = np.stack([(cols - cx) / fx * z, (rows - cy) / fy * z, z], axis=1)
    return points, target.conf[rows, cols].astype(np.float64)


class FrameTracker:
    """Tracks every frame against the latest keyframe target; `track` returns a `TrackResult`."""

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = params or TrackerParams()
        self.target: KeyframeTarget | None = None
        self._prev_grey: np.ndarray | None = None
        self._uv = np.zeros((0, 2), np.float32)
        self._points = np.zeros((0, 3))
        self._conf = np.zeros(0)
        self._cam_T_kf: np.ndarray | None = None
        self._motion: list[tuple[int, np.ndarray]] = []
        self._corners: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._matcher = OrbMatcher()
        p = self.params
        self._lk = {
            "winSize": (p.lk_window, p.lk_window),
            "maxLevel": p.lk_levels,
            "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
        }

    def set_keyframe(self, target: KeyframeTarget) -> None:
        """Switch to a new keyframe: detect its corners; they are tracked from its own image next."""
        same = self.target is not None and self.target.keyframe_id == target.keyframe_id and self._corners
        if not same:
            self._corners = _corners_with_depth(target, self.params)
        self.target = target
        self._uv, self._points, self._conf = self._corners  # arrays are replaced, never written in place
        self._prev_grey = target.grey
        self._cam_T_kf = None
        self._motion = []

    def relocalise(self, grey: np.ndarray, capture_ns: int | None = None) -> TrackResult:
        """Find the keyframe's points in `grey` by ORB matching (any displacement), then solve PnP.

        On success the matched points become the tracks, so LK carries on from this view.
        """
        matches = self._matcher.match(self.target.grey, _valid_mask(self.target, self.params), grey)
        if len(matches.current_uv) < self.params.min_inliers:
            return self._lost(len(matches.current_uv))
        points, conf = _lift(self.target, matches.keyframe_uv)
        self._uv, self._points, self._conf = matches.current_uv, points, conf
        self._prev_grey = grey
        self._cam_T_kf, self._motion = None, []
        result = self._solve(len(self._uv))
        if not result.lost and capture_ns is not None:
            self._motion = [(capture_ns, self._cam_T_kf)]
        return result

    def advance(self, grey: np.ndarray) -> int:
        """Carry the tracks through one more image without solving a pose; returns the tracks left.

        A keyframe arrives late (the worker took its time): its corners are carried through
        the frames captured since, so that the next `track` bridges one frame gap only.
        """
        if len(self._uv) >= self.params.min_inliers:
            keep, moved = self._flow(grey)
            self._uv, self._points, self._conf = moved[keep], self._points[keep], self._conf[keep]
            self._prev_grey = grey
        return len(self._uv)

    def update_keyframe_pose(self, world_T_cam: np.ndarray) -> None:
        """A pose-graph correction of the current keyframe: keep the tracks, move the anchor."""
        if self.target is not None:
            self.target = _with_pose(self.target, world_T_cam)

    def _lost(self, tracked: int, inliers: int = 0) -> TrackResult:
        keyframe_id = -1 if self.target is None else self.target.keyframe_id
        return TrackResult(
            keyframe_id, None, tracked, inliers, -1, float("nan"), float("nan"), float("nan"), float("nan")
        )

    def _flow(self, grey: np.ndarray, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Forward-backward checked LK from the previous image (from `start` positions when given)."""
        flags = 0 if start is None else cv2.OPTFLOW_USE_INITIAL_FLOW
        guess = None if start is None else start.reshape(-1, 1, 2).copy()
        previous = self._uv.reshape(-1, 1, 2)
        forward, status, _ = cv2.calcOpticalFlowPyrLK(self._prev_grey, grey, previous, guess, flags=flags, **self._lk)
        backward, status_back, _ = cv2.calcOpticalFlowPyrLK(grey, self._prev_grey, forward, None, **self._lk)
        error = np.linalg.norm(backward.reshape(-1, 2) - self._uv, axis=1)
        keep = (status.ravel() == 1) & (status_back.ravel() == 1) & (error < self.params.forward_backward_px)
        inside = np.all((forward.reshape(-1, 2) >= 0) & (forward.reshape(-1, 2) <= IMAGE_SIZE - 1), axis=1)
        return keep & inside, forward.reshape(-1, 2)

    def track(
        self, grey: np.ndarray, capture_ns: int | None = None, world_T_cam_guess: np.ndarray | None = None
    ) -> TrackResult:
        """Pose of the camera that saw `grey` ((224, 224) uint8 view) at `capture_ns`, or a loss.

        `world_T_cam_guess` (another tracker's pose of this frame) seeds LK with the points'
        projections: a late keyframe then reaches the present in one hop.
        """
        if self.target is None or self._prev_grey is None or len(self._uv) < self.params.min_inliers:
            return self._lost(len(self._uv))
        if world_T_cam_guess is not None:
            start = self._project(invert_rigid(world_T_cam_guess) @ self.target.world_T_cam)
        else:
            start = self._predicted_uv(capture_ns)
        keep, moved = self._flow(grey, start)
        self._uv, self._points, self._conf = moved[keep], self._points[keep], self._conf[keep]
        self._prev_grey = grey
        tracked = len(self._uv)
        if tracked < self.params.min_inliers:
            self._motion.clear()
            return self._lost(tracked)
        result = self._solve(tracked)
        if result.lost:
            self._motion.clear()
        elif capture_ns is not None:
            self._motion.append((capture_ns, self._cam_T_kf))
            del self._motion[:-2]
        return result

    def _predicted_uv(self, capture_ns: int | None) -> np.ndarray | None:
        """Where the points should be now under constant velocity: the start for LK after dropped frames."""
        if capture_ns is None or len(self._motion) < 2:
            return None
        (t0, pose0), (t1, pose1) = self._motion
        if t1 <= t0 or capture_ns <= t1:
            return None
        ratio = min((capture_ns - t1) / (t1 - t0), MAX_EXTRAPOLATION)
        step = pose1 @ invert_rigid(pose0)
        partial = rigid(so3.exp(so3.log(step[:3, :3]) * ratio), step[:3, 3] * ratio)
        return self._project(partial @ pose1)

    def _project(self, cam_T_kf: np.ndarray) -> np.ndarray:
        """The tracked points' pixels for a camera at `cam_T_kf`; current positions where behind it."""
        rvec = cv2.Rodrigues(cam_T_kf[:3, :3])[0]
        uv, _ = cv2.projectPoints(self._points, rvec, cam_T_kf[:3, 3], self.target.K, None)
        uv = uv.reshape(-1, 2).astype(np.float32)
        in_front = (self._points @ cam_T_kf[:3, :3].T + cam_T_kf[:3, 3])[:, 2] > 0
        return np.where(in_front[:, None] & np.isfinite(uv), uv, self._uv)

    def _solve(self, tracked: int) -> TrackResult:
        p, target = self.params, self.target
        guess = self._cam_T_kf is not None
        rvec = cv2.Rodrigues(self._cam_T_kf[:3, :3])[0] if guess else None
        tvec = self._cam_T_kf[:3, 3].reshape(3, 1).copy() if guess else None
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            self._points,
            self._uv.astype(np.float64),
            target.K,
            None,
            rvec=rvec,
            tvec=tvec,
            useExtrinsicGuess=guess,
            iterationsCount=p.ransac_iterations,
            reprojectionError=p.ransac_reprojection_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE if guess else cv2.SOLVEPNP_EPNP,
        )
        count = 0 if inliers is None else len(inliers)
        if not ok or count < p.min_inliers or count < p.min_inlier_ratio * tracked:
            self._cam_T_kf = None
            return self._lost(tracked, count)
        index = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(
            self._points[index], self._uv[index].astype(np.float64), target.K, None, rvec, tvec
        )
        cam_T_kf = rigid(cv2.Rodrigues(rvec)[0], tvec.ravel())
        depth = (self._points[index] @ cam_T_kf[:3, :3].T + cam_T_kf[:3, 3])[:, 2]
        if not np.all(np.isfinite(cam_T_kf)) or np.mean(depth > 0) < MIN_IN_FRONT:
            self._cam_T_kf = None  # a degenerate solution with the points behind the camera
            return self._lost(tracked, count)
        self._cam_T_kf = cam_T_kf
        projected, _ = cv2.projectPoints(self._points[index], rvec, tvec, target.K, None)
        rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - self._uv[index]) ** 2, axis=1))))
        ratio = count / tracked
        quality = int(np.clip(round(100 * ratio * min(1.0, count / p.good_inliers)), 1, 100))
        return TrackResult(
            keyframe_id=target.keyframe_id,
            world_T_cam=target.world_T_cam @ invert_rigid(cam_T_kf),
            tracked=tracked,
            inliers=count,
            quality=quality,
            reprojection_px=rms,
            median_depth=float(np.median(depth)),
            mean_conf=float(np.mean(self._conf[index])),
            focal_px=float(0.5 * (target.K[0, 0] + target.K[1, 1])),
        )


def _with_pose(target: KeyframeTarget, world_T_cam: np.ndarray) -> KeyframeTarget:
    return KeyframeTarget(
        target.keyframe_id, target.grey, target.depth, target.conf, target.K, world_T_cam, target.capture_ns
    )
