"""The pose sample every output sends: one per frame, in the vehicle's local FRD frame.

Frames: `local` is the levelled start frame (x forward, y right, z down, origin at the
body's start position, heading zero at start); `body` is FRD. This is the frame pair
ArduPilot and PX4 accept for external vision (`MAV_FRAME_LOCAL_FRD` / `MAV_FRAME_BODY_FRD`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

QUALITY_LOST = -1


@dataclass(frozen=True)
class PoseSample:
    """One streamed pose.

    `capture_ns` is the camera's capture time (host monotonic ns), `send_ns` is filled by the
    output when it hands the bytes to the link. `position_local` is metres, `quat_wxyz_local_body`
    rotates body vectors into the local frame, `velocity_body` m/s and `angular_velocity_body`
    rad/s in the body frame. Covariances are 6x6 (x, y, z, roll, pitch, yaw) and 3x3, both in
    SI units. `quality` is 1..100, or -1 when tracking is lost (the pose is then the last good one).
    """

    capture_ns: int
    seq: int
    position_local: np.ndarray
    quat_wxyz_local_body: np.ndarray
    velocity_body: np.ndarray
    angular_velocity_body: np.ndarray
    pose_covariance: np.ndarray
    velocity_covariance: np.ndarray
    quality: int
    reset_counter: int
    keyframe_id: int
    tracked_points: int
    inliers: int

    def __post_init__(self) -> None:
        shapes = {
            "position_local": (3,),
            "quat_wxyz_local_body": (4,),
            "velocity_body": (3,),
            "angular_velocity_body": (3,),
            "pose_covariance": (6, 6),
            "velocity_covariance": (3, 3),
        }
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"PoseSample.{name} must have shape {shape}, got {np.shape(getattr(self, name))}")
        if self.quality != QUALITY_LOST and not 1 <= self.quality <= 100:
            raise ValueError(f"PoseSample.quality must be 1..100 or -1, got {self.quality}")
        if not 0 <= self.reset_counter <= 255:
            raise ValueError(f"PoseSample.reset_counter must be 0..255, got {self.reset_counter}")

    @property
    def lost(self) -> bool:
        return self.quality == QUALITY_LOST


def upper_triangle(matrix: np.ndarray) -> list[float]:
    """Row-major upper-right triangle of a square matrix, MAVLink's covariance layout (21 or 6 values)."""
    rows, cols = np.triu_indices(matrix.shape[0])
    return [float(v) for v in matrix[rows, cols]]


class PoseSink(Protocol):
    """Anything that streams pose samples; `submit` must never block the frame loop. `label` names
    it in the summary's `links` and the closing lines (`mavlink`, `udp_json`, `ros2_bag`)."""

    label: str

    def submit(self, sample: PoseSample) -> None: ...

    def close(self) -> None: ...


def close_all(sinks: Sequence[PoseSink]) -> None:
    """Close every sink, even if one of them fails to close cleanly."""
    for sink in sinks:
        sink.close()
