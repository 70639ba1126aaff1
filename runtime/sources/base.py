"""The one frame-source interface every input implements."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vista_edge.pass_check import OdometryPose


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading: time (monotonic ns), gyro (rad/s) and accelerometer (m/s^2), sensor frame."""

    timestamp_ns: int
    gyro: np.ndarray
    accel: np.ndarray


@dataclass(frozen=True)
class Frame:
    """One captured image.

    `timestamp_ns` is the capture time: host-monotonic for live cameras, the recording's
    own clock for files (TUM / EuRoC timestamps). `depth` is metres, aligned to `rgb`.
    `source_ns` is the recording's own time of a frame replayed like a camera (None live),
    so that its poses can be evaluated against the recording's ground truth. `odometry` is what
    the live tracker knew of the frame when it offered it to the keyframe process (the passes
    are checked against it).
    """

    rgb: np.ndarray
    timestamp_ns: int
    seq: int
    depth: np.ndarray | None = None
    imu: tuple[ImuSample, ...] = ()
    intrinsics: np.ndarray | None = None
    source_ns: int | None = None
    odometry: OdometryPose | None = None

    def __post_init__(self) -> None:
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3 or self.rgb.dtype != np.uint8:
            raise ValueError(f"Frame.rgb must be (H, W, 3) uint8, got {self.rgb.shape} {self.rgb.dtype}")

    @property
    def timestamp_s(self) -> float:
        return self.timestamp_ns * 1e-9


class FrameSource(Protocol):
    """An iterable of frames that owns a device or file handle."""

    name: str

    def __iter__(self) -> Iterator[Frame]: ...

    def expected_frames(self) -> int | None:
        """Total frames for recorded input (progress bars), None for live cameras."""
        ...

    def close(self) -> None: ...
