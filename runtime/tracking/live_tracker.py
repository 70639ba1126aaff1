"""The frame loop's tracker: the odometry's poses, placed in the SLAM world by the keyframes.

`LiveTracker` owns the odometry (`odometry.Odometry`, on the camera's working image) and its
alignment to the SLAM world (`alignment.Alignment`). A network keyframe (`KeyframeAnchor`) does
three things, none of which the odometry depends on to keep going:

- its intrinsics (mapped to the working image) let the odometry start, once;
- its depth at the tracks of its own frame, converted to odometry units, gives points to the
  tracks that had none (a turn on the spot); it starts the odometry when it has not started,
  and starts it afresh when the current session has no alignment and this keyframe's frame is
  not in it (after a loss: the keyframe is the fastest way back to metres);
- its pose and that depth give an alignment sample, if its pass is trusted (pose confidence at
  least the official `rel_pose_thres`, 0.75): a weak pass does not correct.

A frame is tracked only when the odometry has a pose and its session has an alignment: a pose
in unknown units never leaves.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from runtime.tracking.alignment import Alignment, AnchorSample, depth_ratio
from runtime.tracking.anchor import KeyframeAnchor, TrackResult, implausible_intrinsics, transform_pose, valid_mask
from runtime.tracking.camera import ViewMapping
from runtime.tracking.odometry import Odometry
from runtime.tracking.odometry_types import FrameRecord, OdometryParams
from vista_edge.frontend import IMAGE_SIZE
from vista_edge.geometry import se3, sim3
from vista_edge.pass_check import OdometryPose


@dataclass(frozen=True)
class LiveTrackerParams:
    odometry: OdometryParams = field(default_factory=OdometryParams)
    trusted_pose_conf: float = 0.75  # the official rel_pose_thres
    conf_quantile: float = 0.3  # the least confident 30 % of a pointmap gives no depth
    good_inliers: int = 120  # quality saturates here
    anchors_kept: int = 4
    max_width: int = 640


class LiveTracker:
    """See the module docstring."""

    def __init__(self, params: LiveTrackerParams | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.params = params or LiveTrackerParams()
        self.odometry = Odometry(self.params.odometry, clock)
        self.alignment = Alignment()
        self.anchors: OrderedDict[int, KeyframeAnchor] = OrderedDict()
        self.refused: dict[int, str] = {}
        self.untrusted = 0  # keyframes whose weak pass did not correct
        self.depth_starts = 0  # odometry sessions started from a keyframe's depth
        self.mapping: ViewMapping | None = None
        self.newest: int | None = None
        self._pending: list[KeyframeAnchor] = []
        self._last_depth = float("nan")  # median depth of the last tracked frame's points, odometry units

    def track(self, rgb: np.ndarray, capture_ns: int) -> TrackResult:
        """This frame's camera pose in the SLAM world, or a loss."""
        if self.mapping is None:
            self.mapping = ViewMapping.for_camera(rgb.shape[1], rgb.shape[0], self.params.max_width)
        frame = self.odometry.step(self.mapping.working_grey(rgb), capture_ns)
        if np.isfinite(frame.median_depth):
            self._last_depth = frame.median_depth
        pending, self._pending = self._pending, []
        for anchor in pending:  # keyframes of this very frame (no latency at all)
            self._take(anchor)
        if frame.cam_T_world is not None and frame.session != self.alignment.session():
            self.alignment.forget()
        return self._result(frame.cam_T_world, frame.tracked, frame.inliers, frame.residual_px, frame.median_depth)

    def add_anchor(self, anchor: KeyframeAnchor) -> None:
        """A network keyframe: intrinsics, depth and (if trusted) an alignment sample; see the module docstring."""
        reason = implausible_intrinsics(anchor.K)
        if reason is not None:
            self.refused[anchor.keyframe_id] = reason
            return
        self.anchors[anchor.keyframe_id] = anchor
        self.newest = anchor.keyframe_id
        while len(self.anchors) > self.params.anchors_kept:
            self.anchors.popitem(last=False)
        self._take(anchor)

    def _take(self, anchor: KeyframeAnchor) -> None:
        vo = self.odometry
        if self.mapping is None or anchor.capture_ns > vo.last_ns:
            self._pending.append(anchor)  # its frame is not tracked yet
            return
        if vo.K is None:
            vo.K = self.mapping.working_K(anchor.K)
        record = vo.history.get(anchor.capture_ns)
        if record is None:
            return
        view_depth = self._depth_at(anchor, record)
        pass_scale = float(sim3.scale(anchor.world_T_cam))
        world_depth = view_depth * pass_scale
        aligned = self.alignment.world_T_vo is not None and self.alignment.session() == vo.session
        unreachable = record.cam_T_world is None or record.session != vo.session
        if not vo.started or (unreachable and not aligned):
            # nothing to align the current session with this keyframe: start one from its depth
            # (its frame's tracks that are still alive), aligned by this keyframe from the start
            if vo.start_from_depth(record, world_depth):
                self.depth_starts += 1
                start = replace(record, cam_T_world=np.eye(4), session=vo.session)
                self._sample(anchor, start, 1.0)
            return
        if unreachable:
            return
        ratio = depth_ratio(world_depth, record.depth)
        if ratio is None:
            return
        vo.add_depth(record, world_depth / ratio)
        self._sample(anchor, record, ratio)

    def update_poses(self, world_T_keyframes: dict[int, np.ndarray]) -> bool:
        """Pose-graph results; True when they moved the alignment."""
        return self.alignment.move(dict(world_T_keyframes))

    def world_T_cam(self, cam_T_world: np.ndarray) -> np.ndarray | None:
        """An odometry pose in the SLAM world (None before the session is aligned)."""
        if self.alignment.world_T_vo is None:
            return None
        return transform_pose(self.alignment.world_T_vo, se3.inverse(cam_T_world))

    def odometry_pose(self) -> OdometryPose | None:
        """The odometry's pose of the newest frame, for the keyframe process's pass check (None while lost)."""
        vo = self.odometry
        if vo.last_pose is None or not np.isfinite(self._last_depth):
            return None
        return OdometryPose(vo.session, vo.last_pose, self._last_depth)

    def overlap(self) -> float:
        """Share of the newest keyframe's tracks (in its own frame) still tracked now."""
        anchor = self.anchors.get(self.newest) if self.newest is not None else None
        record = self.odometry.history.get(anchor.capture_ns) if anchor is not None else None
        if record is None or not len(record.ids) or not self.odometry.history:
            return 0.0
        now = next(reversed(self.odometry.history.values()))
        return float(np.isin(record.ids, now.ids).mean())

    # -- helpers -------------------------------------------------------------------------------

    def _sample(self, anchor: KeyframeAnchor, record: FrameRecord, ratio: float) -> None:
        if anchor.pose_conf < self.params.trusted_pose_conf:
            self.untrusted += 1
            return
        self.alignment.add(
            AnchorSample(
                anchor.keyframe_id, record.session, np.asarray(anchor.world_T_cam, float), record.cam_T_world, ratio
            )
        )

    def _depth_at(self, anchor: KeyframeAnchor, record: FrameRecord) -> np.ndarray:
        """The keyframe's z-depth (pass units) at a record's track pixels; NaN off its confident pixels."""
        view_uv = self.mapping.to_view(record.uv)
        cols = np.round(view_uv[:, 0]).astype(int)
        rows = np.round(view_uv[:, 1]).astype(int)
        inside = (cols >= 0) & (rows >= 0) & (cols < IMAGE_SIZE) & (rows < IMAGE_SIZE)
        depth = np.full(len(record.ids), np.nan)
        valid = valid_mask(anchor, self.params.conf_quantile)
        r, c = rows[inside], cols[inside]
        ok = valid[r, c]
        values = np.where(ok, anchor.depth[r, c], np.nan)
        depth[inside] = values
        return depth

    def _result(
        self, cam_T_world: np.ndarray | None, tracked: int, inliers: int, residual_px: float, vo_depth: float
    ) -> TrackResult:
        keyframe_id = -1 if self.newest is None else self.newest
        pose = None if cam_T_world is None else self.world_T_cam(cam_T_world)
        if pose is None:
            nan = float("nan")
            return TrackResult(keyframe_id, None, tracked, inliers, -1, nan, nan, nan, nan)
        scale = float(sim3.scale(self.alignment.world_T_vo))
        quality = int(
            np.clip(round(100 * inliers / max(tracked, 1) * min(1.0, inliers / self.params.good_inliers)), 1, 100)
        )
        return TrackResult(
            keyframe_id=keyframe_id,
            world_T_cam=pose,
            tracked=tracked,
            inliers=inliers,
            quality=quality,
            reprojection_px=residual_px if np.isfinite(residual_px) else 1.0,
            median_depth=(vo_depth if np.isfinite(vo_depth) else self._last_depth) * scale,
            mean_conf=3.0,
            focal_px=float(self.odometry.K[0, 0]),
            anchored=inliers,
        )
