"""Where the odometry's frame sits in the SLAM world: a Sim(3) fitted to the network's keyframes.

The odometry has its own origin and its own (arbitrary, slowly drifting) scale. Each keyframe
whose pass is trusted gives one sample: the odometry's pose of that very frame, the keyframe's
SLAM pose, and the scale between them from depth — the keyframe's depth against the
odometry's at the points both see, whose median ratio is robust to the few points either got
wrong. The alignment is fitted over the newest `window` samples of the current odometry
session: the median scale, the chordal mean of the rotations, the mean of the translations.
A pose-graph correction of a keyframe moves its sample, so the alignment follows the graph.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from vista_edge.geometry import se3, sim3, so3


@dataclass(frozen=True)
class AnchorSample:
    """One keyframe as alignment sees it; `ratio` is world units per odometry unit."""

    keyframe_id: int
    session: int
    world_T_cam: np.ndarray  # Sim(3), the keyframe's pass units -> world
    vo_cam_T_world: np.ndarray  # rigid, the odometry's pose of the same frame
    ratio: float


def depth_ratio(world_depth: np.ndarray, vo_depth: np.ndarray, min_points: int = 12) -> float | None:
    """Median of world / odometry depth over points valid in both, or None when too few agree."""
    ok = np.isfinite(world_depth) & np.isfinite(vo_depth) & (world_depth > 0) & (vo_depth > 0)
    if ok.sum() < min_points:
        return None
    ratios = world_depth[ok] / vo_depth[ok]
    median = float(np.median(ratios))
    spread = float(np.median(np.abs(ratios / median - 1.0)))
    return median if spread < 0.25 else None  # depths that disagree this much share no scale


def chordal_mean(rotations: np.ndarray) -> np.ndarray:
    """The rotation nearest to the mean of (N, 3, 3) rotations (Frobenius norm)."""
    return so3.project(rotations.sum(axis=0))


class Alignment:
    """world_T_vo (Sim(3)) from the newest samples of the current session; see the module docstring."""

    def __init__(self, window: int = 4) -> None:
        self._samples: deque[AnchorSample] = deque(maxlen=window)
        self.world_T_vo: np.ndarray | None = None

    def add(self, sample: AnchorSample) -> None:
        if self._samples and self._samples[-1].session != sample.session:
            self._samples.clear()  # a new odometry session shares nothing with the old one
        self._samples.append(sample)
        self.world_T_vo = self._fit()

    def forget(self) -> None:
        """The odometry started afresh: nothing of the old alignment holds."""
        self._samples.clear()
        self.world_T_vo = None

    def move(self, world_T_keyframes: dict[int, np.ndarray]) -> bool:
        """Pose-graph results for sampled keyframes; True when the alignment changed."""
        moved = False
        for k, sample in enumerate(self._samples):
            pose = world_T_keyframes.get(sample.keyframe_id)
            if pose is not None and not np.allclose(pose, sample.world_T_cam):
                self._samples[k] = replace(sample, world_T_cam=np.asarray(pose, np.float64))
                moved = True
        if moved:
            self.world_T_vo = self._fit()
        return moved

    def session(self) -> int | None:
        return self._samples[-1].session if self._samples else None

    def _fit(self) -> np.ndarray | None:
        if not self._samples:
            return None
        samples = list(self._samples)
        scale = float(np.median([s.ratio for s in samples]))
        world_R_cam = [sim3.rotation(s.world_T_cam) for s in samples]
        world_R_vo = chordal_mean(
            np.stack([R @ s.vo_cam_T_world[:3, :3] for R, s in zip(world_R_cam, samples, strict=True)])
        )
        vo_centres = np.stack([se3.inverse(s.vo_cam_T_world)[:3, 3] for s in samples])
        world_centres = np.stack([s.world_T_cam[:3, 3] for s in samples])
        translation = np.mean(world_centres - scale * vo_centres @ world_R_vo.T, axis=0)
        return sim3.from_rotation_translation_scale(world_R_vo, translation, scale)
