"""Live only: every network pass is checked against the tracker's visual odometry.

At the keyframe spacing a robot's CPU allows, adjacent keyframes overlap little and the
network's pass between them is sometimes confidently wrong; the official rule accepts every
adjacent pass, and one wrong pass then moves everything after it. The odometry has tracked
every frame in between, so its relative motion between the two keyframes' frames is a second,
independent measurement. A pass whose rotation differs from it by more than `max_rotation_deg`,
or whose translation points more than `max_direction_deg` away from it (where the odometry's
baseline is long enough to have a direction), contradicts it:

- a non-adjacent pass (a neighbour or loop pass) is rejected;
- an adjacent pass keeps its pointmaps (the new keyframe needs a node) but its relative pose
  is the odometry's, in the pass's units (translation scaled by the pass's depth over the
  odometry's at that frame): the odometry holds the keyframe chain together.

Recorded runs have no odometry and never build a `PassCheck`: the official rule holds there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.geometry import se3, sim3, so3


@dataclass(frozen=True)
class OdometryPose:
    """The odometry's view of one frame: session (poses of different sessions share nothing),
    its rigid cam_T_world in odometry units, and the median depth of its tracked points (same units)."""

    session: int
    cam_T_world: np.ndarray
    median_depth: float


@dataclass(frozen=True)
class PassCheckParams:
    max_rotation_deg: float = 6.0
    max_direction_deg: float = 35.0
    min_baseline_ratio: float = 0.05  # baseline / depth below this: the direction is noise


@dataclass(frozen=True)
class Verdict:
    """`agrees`; when it does not, the odometry's pose_ij (camera i in camera j, pass units)."""

    agrees: bool
    pose_ij: np.ndarray | None = None
    rotation_deg: float = 0.0


class PassCheck:
    """Binds the odometry of each keyframe's frame and judges passes; see the module docstring."""

    def __init__(self, params: PassCheckParams | None = None) -> None:
        self.params = params or PassCheckParams()
        self._latest: OdometryPose | None = None
        self._views: dict[int, OdometryPose] = {}
        self.contradicted = 0  # passes rejected or replaced
        self.replaced = 0  # of them, adjacent passes whose pose became the odometry's
        self.placed: set[int] = set()  # views whose first pass was placed by the odometry

    def frame(self, odometry: OdometryPose | None) -> None:
        """The odometry of the frame about to be offered to the keyframe rule."""
        self._latest = odometry

    def bind(self, view: int) -> None:
        """That frame became keyframe `view`."""
        if self._latest is not None:
            self._views[view] = self._latest

    def judge(self, i: int, j: int, pose_ij: np.ndarray, depth_i: np.ndarray) -> Verdict:
        """Pass (i, j): its pose_ij (Sim(3) with unit scale, pass units) and view i's pass depth."""
        a, b = self._views.get(i), self._views.get(j)
        if a is None or b is None or a.session != b.session:
            return Verdict(True)
        odometry_ij = b.cam_T_world @ se3.inverse(a.cam_T_world)  # camera i in camera j, odometry units
        rotation = float(np.degrees(so3.angle(sim3.rotation(pose_ij) @ odometry_ij[:3, :3].T)))
        contradicts = rotation > self.params.max_rotation_deg
        baseline = np.linalg.norm(odometry_ij[:3, 3])
        if not contradicts and baseline > self.params.min_baseline_ratio * a.median_depth:
            t = pose_ij[:3, 3]
            cos = float(t @ odometry_ij[:3, 3]) / max(np.linalg.norm(t) * baseline, 1e-12)
            contradicts = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) > self.params.max_direction_deg
        if not contradicts:
            return Verdict(True, rotation_deg=rotation)
        self.contradicted += 1
        valid = np.isfinite(depth_i) & (depth_i > 0)
        units = float(np.median(depth_i[valid])) / a.median_depth if valid.any() and a.median_depth > 0 else 1.0
        replacement = se3.from_rotation_translation(odometry_ij[:3, :3], odometry_ij[:3, 3] * units)
        if i - j == 1:
            self.placed.add(i)
        return Verdict(False, replacement, rotation)
