"""What `Slam` hands out: one step's outcome, one keyframe as seen now, the run's counters.

Frozen values: the caller may keep them while the pipeline moves on.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vista_edge.mapping import split_sim3


@dataclass(frozen=True)
class StepResult:
    """What one `step()` did. `world_T_cam` is the latest keyframe's pose (SE(3), None before any)."""

    frame_index: int
    is_keyframe: bool
    view_id: int | None
    world_T_cam: np.ndarray | None
    optimized: bool = False
    stopped: bool = False
    needs_stride_restart: bool = False


@dataclass(frozen=True)
class Keyframe:
    """One keyframe as the pipeline sees it now.

    `image_rgb` (224, 224, 3) uint8 and `grey` (224, 224) uint8 are the network's view;
    `depth` (224, 224) is the best node's raw depth in its pass's units (multiply by `scale`
    for world units), `conf` its confidence, `K` its pass's shared intrinsics;
    `world_T_cam_sim3` the best node's Sim(3) pose, `world_T_cam` the same with the scale dropped.
    """

    view_id: int
    frame_index: int
    timestamp: float
    image_rgb: np.ndarray
    grey: np.ndarray
    depth: np.ndarray | None
    conf: np.ndarray | None
    K: np.ndarray | None
    world_T_cam_sim3: np.ndarray

    @property
    def world_T_cam(self) -> np.ndarray:
        return split_sim3(self.world_T_cam_sim3)[0]

    @property
    def scale(self) -> float:
        return split_sim3(self.world_T_cam_sim3)[1]

    def pointmap_cam(self) -> np.ndarray | None:
        """(224, 224, 3) points in this camera's frame, world scale: K^-1 [u, v, 1] · depth · scale."""
        if self.depth is None or self.K is None:
            return None
        from vista_edge.pointcloud import backproject

        return backproject(self.depth * self.scale, self.K)


@dataclass(frozen=True)
class SlamStats:
    """Counters and per-stage seconds (the paper's timing table), for progress and summary.json."""

    frames: int
    keyframes: int
    loops_accepted: int
    loops_rejected: int
    passes_rejected: int
    pgo_runs: int
    loops_merged: int
    deferred_units: int
    passes_shed: int
    last_pgo_seconds: float
    stage_seconds: Mapping[str, float]
