"""What keyframe work hands the frame loop, and the SLAM pipeline behind that interface.

The pipeline steps on the frames the worker (`runtime.live.worker`) takes and publishes
immutable `KeyframeUpdate`s: the newest keyframe with a pointmap (a tracking target), the
corrected poses of all keyframes, and a stereo scale measurement when the frame had depth.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from runtime.live.scale import ScaleParams, depth_to_view, stereo_ratio
from runtime.live.tracking import KeyframeTarget
from runtime.sources.base import Frame


@dataclass(frozen=True)
class KeyframeUpdate:
    """`target` is a new keyframe to track against (None: none new); `world_T_cam` maps keyframe
    ids to their current SE(3) poses; `optimized` says a PGO changed them, `loop_closure` that a loop
    edge was accepted since the previous PGO (its correction may be a genuine jump); `metric_ratio`
    is the stereo-depth scale measured on the new keyframe (metres per world unit), if the frame had depth."""

    target: KeyframeTarget | None
    world_T_cam: Mapping[int, np.ndarray]
    optimized: bool
    metric_ratio: float | None = None
    loop_closure: bool = False


class KeyframeBackend(Protocol):
    def process(self, frame: Frame) -> KeyframeUpdate | None:
        """Step the pipeline on one frame; an update when keyframes were added or moved."""
        ...

    def finish(self) -> None: ...


class SlamBackend:
    """`vista_edge.slam.Slam` behind the `KeyframeBackend` protocol."""

    def __init__(self, slam) -> None:
        self.slam = slam
        self._capture_ns: dict[int, int] = {}
        self._target_id: int | None = None
        self._loops_seen = 0
        self._loop_pending = False  # a loop edge accepted, its PGO not yet applied

    def _loop_closed(self, optimized: bool) -> bool:
        """True for the first PGO result after a loop edge was accepted."""
        loops = self.slam.stats().loops_accepted
        self._loop_pending = self._loop_pending or loops > self._loops_seen
        self._loops_seen = loops
        closed = optimized and self._loop_pending
        self._loop_pending = self._loop_pending and not optimized
        return closed

    def process(self, frame: Frame) -> KeyframeUpdate | None:
        step = self.slam.step(frame.rgb, frame.timestamp_s)
        loop_closure = self._loop_closed(step.optimized)
        if not step.is_keyframe and not step.optimized:
            return None
        if step.is_keyframe:
            self._capture_ns[step.view_id] = frame.timestamp_ns
        count = self.slam.keyframe_count
        keyframes = [self.slam.keyframe(v) for v in range(count)]
        poses = {kf.view_id: kf.world_T_cam for kf in keyframes}
        target, ratio = None, None
        newest = next((kf for kf in reversed(keyframes) if kf.depth is not None and kf.K is not None), None)
        if newest is not None and newest.view_id != self._target_id:
            self._target_id = newest.view_id
            depth_world = (newest.depth * newest.scale).astype(np.float32)
            target = KeyframeTarget(
                keyframe_id=newest.view_id,
                grey=newest.grey,
                depth=depth_world,
                conf=newest.conf,
                K=np.asarray(newest.K, dtype=np.float64),
                world_T_cam=newest.world_T_cam,
                capture_ns=self._capture_ns.get(newest.view_id, frame.timestamp_ns),
            )
            if frame.depth is not None and newest.view_id == step.view_id:
                ratio = stereo_ratio(depth_to_view(frame.depth), depth_world, newest.conf, ScaleParams())
        return KeyframeUpdate(
            target=target, world_T_cam=poses, optimized=step.optimized, metric_ratio=ratio, loop_closure=loop_closure
        )

    def finish(self) -> None:
        self.slam.finish()
