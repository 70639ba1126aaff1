"""What the odometry is configured with, remembers of each frame, and answers for each frame."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from runtime.tracking.bundle_adjustment import BundleParams
from runtime.tracking.initialisation import InitParams
from runtime.tracking.pnp import PnpParams
from runtime.tracking.tracks import TrackParams
from runtime.tracking.triangulation import TriangulationParams
from vista_edge.geometry import se3, so3

MAX_EXTRAPOLATION = 10.0  # frames' worth of constant-velocity prediction across a gap


@dataclass(frozen=True)
class OdometryParams:
    tracks: TrackParams = field(default_factory=TrackParams)
    pnp: PnpParams = field(default_factory=PnpParams)
    triangulation: TriangulationParams = field(default_factory=TriangulationParams)
    init: InitParams = field(default_factory=InitParams)
    bundle: BundleParams = field(default_factory=lambda: BundleParams(iterations=3))
    window: int = 5  # keyframes in the bundle adjustment
    fixed: int = 2  # oldest window keyframes held fixed (gauge and scale)
    keyframe_min_frames: int = 4
    keyframe_max_frames: int = 10
    keyframe_points_ratio: float = 0.5  # fewer tracked points than this share of the last keyframe's: a keyframe
    keyframe_flow_px: float = 30.0  # median track motion since the last keyframe beyond this: a keyframe
    thin_points: int = 60  # fewer points than this: long-lived tracks join at the median depth
    drop_px: float = 4.0  # a track this far off the solved pose is a bad track: it ends
    cull_px: float = 3.0  # after the bundle adjustment, a point this far off in any keyframe leaves
    history_frames: int = 150  # frame records kept for late keyframes (5 s at 30 Hz)
    relocalise_every: int = 3
    restart_after: int = 6  # lost frames before the odometry starts afresh


@dataclass(frozen=True)
class FrameRecord:
    """What the odometry knew of one frame: its pose (None if lost), session, its tracks and their depths."""

    capture_ns: int
    cam_T_world: np.ndarray | None
    session: int
    ids: np.ndarray
    uv: np.ndarray
    depth: np.ndarray  # (N,) each track's point depth in this camera then (NaN: none, or a guessed one)


@dataclass(frozen=True)
class OdometryFrame:
    """One frame's outcome; `cam_T_world` None when lost."""

    cam_T_world: np.ndarray | None
    session: int
    tracked: int  # tracks with a point
    inliers: int
    residual_px: float
    median_depth: float
    keyframe: bool


def constant_velocity(motion: Sequence[tuple[int, np.ndarray]], capture_ns: int) -> np.ndarray | None:
    """cam_T_world at `capture_ns` from the last two (capture_ns, cam_T_world), under constant velocity."""
    if not motion:
        return None
    if len(motion) < 2:
        return motion[-1][1]
    (t0, pose0), (t1, pose1) = motion
    if t1 <= t0 or capture_ns <= t1:
        return pose1
    ratio = min((capture_ns - t1) / (t1 - t0), MAX_EXTRAPOLATION)
    delta = pose1 @ se3.inverse(pose0)  # camera motion t0 -> t1, in the camera frame
    step = se3.from_rotation_translation(so3.exp(so3.log(delta[:3, :3]) * ratio), delta[:3, 3] * ratio)
    return step @ pose1
