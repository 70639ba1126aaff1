"""What keyframe work hands the frame loop, and the SLAM pipeline behind that interface.

The keyframe process publishes immutable, versioned `MapSnapshot`s, one direction only: a new
keyframe anchor (what tracking needs of it), the current Sim(3) poses of the newest keyframes,
how many loop edges a merged pose-graph result covers, and a stereo scale measurement when the
frame had depth. The frame loop never patches keyframe-side objects, and the keyframe side
never reads frame-loop state beyond the frames it is handed.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from runtime.sources.base import Frame
from runtime.stream.scale import ScaleParams, depth_to_view, stereo_ratio
from runtime.tracking.anchor import KeyframeAnchor

POSE_WINDOW = 8  # keyframes whose poses every snapshot carries (the tracker keeps fewer)
MAX_QUEUED_UNITS = 3  # beyond this, the oldest extra neighbour passes give way to new anchors


@dataclass(frozen=True)
class MapSnapshot:
    """One published state of the keyframe side.

    `generation` increases by one per snapshot; `anchor` is a new keyframe to track against
    (None: none new); `world_T_keyframes` maps the newest keyframes' ids to the Sim(3) poses of their first nodes
    (whose pointmaps the anchors carry);
    `loops_merged` counts loop edges covered by merged pose-graph results (a rise means a loop
    closure reached the poses); `keyframes` is the graph's keyframe count; `metric_ratio` the
    stereo-depth scale of the new keyframe (metres per world unit), if its frame had depth.
    """

    generation: int
    anchor: KeyframeAnchor | None
    world_T_keyframes: Mapping[int, np.ndarray]
    loops_merged: int
    keyframes: int
    metric_ratio: float | None = None
    detail: MapDetail | None = None


@dataclass(frozen=True)
class MapDetail:
    """What watchers of the map need beyond tracking (the live view, the ROS 2 bag): the anchor's RGB view
    (224, 224, 3); every keyframe's first-node Sim(3) pose when the pose graph moved them (None
    otherwise); every accepted loop edge when their count rose (None otherwise); seconds per stage."""

    image_rgb: np.ndarray | None
    world_T_keyframes: Mapping[int, np.ndarray] | None
    loop_edges: tuple[tuple[int, int], ...] | None
    stage_seconds: Mapping[str, float]


class SlamBackend:
    """`vista_edge.slam.Slam` (the live scheduling policy) behind the keyframe process's calls.

    The queue of deferred units stays within `max_queued`: past it, the oldest extra neighbour
    passes are shed (loop searches and PGOs never are), so anchors do not wait behind it.
    Every snapshot carries a `MapDetail` too: a few hundred kB per keyframe on the pipe, much less
    than the frames coming the other way, and no switch has to cross the spawn for a watcher.
    """

    def __init__(self, slam, max_queued: int = MAX_QUEUED_UNITS) -> None:
        self.slam = slam
        self.max_queued = max_queued
        self._generation = 0
        self._loops_sent = 0

    @property
    def backlog(self) -> int:
        """Units of keyframe work (passes, loop search, PGO) queued behind the anchors."""
        return self.slam.deferred_units

    def wants_frame(self, urgent: bool) -> bool:
        """A new frame (an anchor) before queued work: when idle, or when tracking needs one and the
        queue is within bounds — loop searches and PGOs are not shed, so past the bound they run first."""
        return self.backlog == 0 or (urgent and self.backlog <= self.max_queued)

    def _pose_conf(self, view_id: int) -> float:
        """How far the anchor's pose can be trusted: its first pass's confidence, or full when the
        odometry placed it (its pass contradicted the odometry: the pose is the odometry's)."""
        check = self.slam.pass_check
        if check is not None and view_id in check.placed:
            return 1.0
        return self.slam.first_pass_confidence(view_id)

    def take_frame(self, frame: Frame, chosen_ns: int | None = None) -> MapSnapshot | None:
        """Offer a frame to the keyframe rule; a snapshot with its anchor when it became a keyframe."""
        chosen_ns = time.monotonic_ns() if chosen_ns is None else chosen_ns
        stamp_ns = frame.source_ns if frame.source_ns is not None else frame.timestamp_ns
        if self.slam.pass_check is not None:
            self.slam.pass_check.frame(frame.odometry)
        step = self.slam.step(frame.rgb, stamp_ns * 1e-9)  # a replayed recording keeps its own clock
        anchor, ratio = None, None
        if step.is_keyframe and step.view_id is not None:
            keyframe = self.slam.keyframe(step.view_id)
            if keyframe.depth is not None and keyframe.K is not None:
                anchor = KeyframeAnchor(
                    keyframe_id=step.view_id,
                    grey=keyframe.grey,
                    depth=keyframe.depth.astype(np.float32),
                    conf=keyframe.conf.astype(np.float32),
                    K=np.asarray(keyframe.K, dtype=np.float64),
                    world_T_cam=self.slam.first_node_pose(step.view_id).copy(),
                    pose_conf=self._pose_conf(step.view_id),
                    capture_ns=frame.timestamp_ns,
                    chosen_ns=chosen_ns,
                )
                if frame.depth is not None:
                    depth_world = (keyframe.depth * keyframe.scale).astype(np.float32)
                    ratio = stereo_ratio(depth_to_view(frame.depth), depth_world, keyframe.conf, ScaleParams())
        self.slam.shed_deferred_passes(self.max_queued)
        if anchor is None and not step.optimized:
            return None
        return self._snapshot(anchor, ratio, moved=step.optimized)

    def run_deferred(self) -> MapSnapshot | None:
        """One queued unit; a snapshot when it (or a finished background PGO) moved poses."""
        moved = self.slam.run_deferred()
        return self._snapshot(None, None, moved=True) if moved else None

    def _snapshot(self, anchor: KeyframeAnchor | None, ratio: float | None, *, moved: bool) -> MapSnapshot:
        self._generation += 1
        count = self.slam.graph.view_count
        poses = {v: self.slam.first_node_pose(v).copy() for v in range(max(0, count - POSE_WINDOW), count)}
        stats = self.slam.stats()
        detail = self._detail(anchor, stats, moved)
        return MapSnapshot(self._generation, anchor, poses, stats.loops_merged, count, ratio, detail)

    def _detail(self, anchor: KeyframeAnchor | None, stats, moved: bool) -> MapDetail:
        """All poses only when the pose graph moved them, loop edges only when new ones came."""
        slam = self.slam
        image = slam.keyframe(anchor.keyframe_id).image_rgb if anchor is not None else None
        poses = None
        if moved:
            poses = {v: slam.first_node_pose(v).copy() for v in range(slam.graph.view_count)}
        edges = None
        if stats.loops_accepted != self._loops_sent:
            self._loops_sent = stats.loops_accepted
            edges = tuple(slam.loop_edges())
        return MapDetail(image, poses, edges, dict(stats.stage_seconds))

    def finish(self) -> None:
        self.slam.finish()
