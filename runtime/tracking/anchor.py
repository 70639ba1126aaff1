"""What tracking works with: a keyframe anchor, a frame's result, and the geometry between them.

`KeyframeAnchor` is what the keyframe process hands the tracker of one keyframe; `TrackResult`
is one frame's outcome; `lift` turns anchor pixels into points with the anchor's depth, and
`transform_pose` carries a rigid camera pose along a Sim(3) world correction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.frontend import IMAGE_SIZE
from vista_edge.geometry import camera, se3, sim3


@dataclass(frozen=True)
class KeyframeAnchor:
    """What tracking needs of one keyframe.

    `grey` (224, 224) uint8 network view; `depth` (224, 224) z-depth in its pass's units;
    `conf` (224, 224) >= 1; `K` (3, 3) of the 224 view; `world_T_cam` its Sim(3) pose
    ([[s R, t], [0, 1]], pass units -> world); `capture_ns` when its frame was captured and
    `chosen_ns` when the keyframe process took it (host monotonic clock); `pose_conf` the
    network's confidence in the pass that placed it (below `trusted_pose_conf`, tracking's own
    pose of that frame places it instead).
    """

    keyframe_id: int
    grey: np.ndarray
    depth: np.ndarray
    conf: np.ndarray
    K: np.ndarray
    world_T_cam: np.ndarray
    capture_ns: int
    chosen_ns: int = 0
    pose_conf: float = 1.0

    def __post_init__(self) -> None:
        size = (IMAGE_SIZE, IMAGE_SIZE)
        if self.grey.shape != size or self.grey.dtype != np.uint8:
            raise ValueError(f"KeyframeAnchor.grey must be {size} uint8, got {self.grey.shape} {self.grey.dtype}")
        if self.depth.shape != size or self.conf.shape != size:
            raise ValueError(f"KeyframeAnchor depth and conf must be {size}")
        if self.K.shape != (3, 3) or self.world_T_cam.shape != (4, 4):
            raise ValueError("KeyframeAnchor needs a (3, 3) K and a (4, 4) world_T_cam")


@dataclass(frozen=True)
class TrackResult:
    """One frame's tracking outcome; `world_T_cam` (SE(3), world units) is None when lost.

    `reprojection_px` is the inliers' RMS error, `median_depth` their depth in world units,
    `mean_conf` the keyframe confidence at the inliers — inputs of the pose covariance.
    `anchored` counts inliers from keyframe pointmaps (the rest were triangulated).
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
    anchored: int = 0

    @property
    def lost(self) -> bool:
        return self.world_T_cam is None


MIN_FOV_DEG = 10.0  # a long telephoto
MAX_FOV_DEG = 170.0  # a fisheye


def implausible_intrinsics(K: np.ndarray) -> str | None:
    """Why a keyframe's estimated K cannot be a camera's (None when it can).

    The network's focal length comes from its own pointmap; an untrained or wrong model gives
    a negative or absurd one, and tracking on it would stream confident garbage (PnP still fits).
    """
    fx, fy = float(K[0, 0]), float(K[1, 1])
    if not (np.all(np.isfinite(K)) and fx > 0 and fy > 0):
        return f"focal length {fx:.3g} px"
    fov = (
        np.degrees(2 * np.arctan(0.5 * IMAGE_SIZE / min(fx, fy))),
        np.degrees(2 * np.arctan(0.5 * IMAGE_SIZE / max(fx, fy))),
    )
    if max(fov) > MAX_FOV_DEG or min(fov) < MIN_FOV_DEG:
        return f"field of view {min(fov):.0f}-{max(fov):.0f} deg"
    return None


def transform_pose(correction: np.ndarray, world_T_cam: np.ndarray) -> np.ndarray:
    """A rigid camera pose carried by a Sim(3) world correction: its centre mapped, its axes rotated."""
    rotation, scale = sim3.split(correction)
    return se3.from_rotation_translation(
        rotation[:3, :3] @ world_T_cam[:3, :3], scale * rotation[:3, :3] @ world_T_cam[:3, 3] + correction[:3, 3]
    )


def valid_mask(anchor: KeyframeAnchor, quantile: float) -> np.ndarray:
    """Pixels with valid depth and confidence above the `quantile` of the valid ones."""
    valid = np.isfinite(anchor.depth) & (anchor.depth > 0) & np.isfinite(anchor.conf)
    if not valid.any():
        return valid
    return valid & (anchor.conf >= np.quantile(anchor.conf[valid], quantile))


def lift(anchor: KeyframeAnchor, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe pixels (N, 2) -> points (N, 3) in its camera frame (pass units) and confidences (N,)."""
    rows, cols = pixels(uv)
    z = anchor.depth[rows, cols].astype(np.float64)
    # The depth belongs to integer pixel indices (the pass's convention), so lift those.
    return camera.backproject(cols, rows, z, anchor.K), anchor.conf[rows, cols].astype(np.float64)


def pixels(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the integer pixels nearest to `uv` (N, 2), inside the 224 view."""
    cols = np.clip(np.round(uv[:, 0]).astype(int), 0, IMAGE_SIZE - 1)
    rows = np.clip(np.round(uv[:, 1]).astype(int), 0, IMAGE_SIZE - 1)
    return rows, cols
