"""A timestamped camera trajectory: the unit that formats read and write and evaluation compares.

Poses are camera-to-world (`p_world = world_T_cam @ p_cam`), the TUM and ViSTA-SLAM convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """`timestamps` (N,) float64 seconds, strictly increasing; `world_T_cam` (N, 4, 4) float64 rigid poses.

    A monocular trajectory carries its arbitrary scale in the translations; rotations stay orthonormal.
    """

    timestamps: np.ndarray
    world_T_cam: np.ndarray

    def __post_init__(self) -> None:
        timestamps = np.asarray(self.timestamps, dtype=np.float64)
        world_T_cam = np.asarray(self.world_T_cam, dtype=np.float64)
        if timestamps.ndim != 1:
            raise ValueError(f"timestamps must be (N,), got {timestamps.shape}")
        if world_T_cam.shape != (len(timestamps), 4, 4):
            raise ValueError(f"world_T_cam must be ({len(timestamps)}, 4, 4), got {world_T_cam.shape}")
        if not (np.all(np.isfinite(timestamps)) and np.all(np.isfinite(world_T_cam))):
            raise ValueError("timestamps and poses must be finite")
        if np.any(np.diff(timestamps) <= 0):
            raise ValueError("timestamps must be strictly increasing")
        if not np.allclose(world_T_cam[:, 3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError("the last row of every pose must be [0, 0, 0, 1]")
        timestamps.flags.writeable = False
        world_T_cam.flags.writeable = False
        object.__setattr__(self, "timestamps", timestamps)
        object.__setattr__(self, "world_T_cam", world_T_cam)

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def positions_xyz(self) -> np.ndarray:
        """(N, 3) camera centres in the world frame."""
        return self.world_T_cam[:, :3, 3]

    def subset(self, indices: np.ndarray) -> Trajectory:
        """The poses at `indices` (increasing), as a new trajectory."""
        return Trajectory(self.timestamps[indices], self.world_T_cam[indices])
