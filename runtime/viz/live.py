"""A live run as view events: the keyframe side's snapshots and each frame's step.

`subscribe(events)` registers with the frame loop's `LiveEvents`. Each `MapSnapshot`'s anchor
(depth, confidence, K, first-node pose, the `MapDetail`'s RGB view), the poses a pose-graph merge
moved and new loop edges go to the view; each frame's step adds the frame: the tracker's world
pose (None while lost), quality, the frame-loop and keyframe-stage milliseconds, counters, and an
image at `IMAGE_HZ`. Per-frame events are rate-limited to `FRAME_HZ`; everything here is a few
attribute reads and a non-blocking put.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from runtime.viz.events import FrameView, KeyframeView, LoopEdges, MapPoses
from runtime.viz.logger import RateLimit, VizLogger

if TYPE_CHECKING:  # the frame loop's events: the view only reads them
    from runtime.live.events import FrameStepped, LiveEvents

FRAME_HZ = 10.0
IMAGE_HZ = 2.0


class LiveViz:
    """See the module docstring."""

    def __init__(self, logger: VizLogger) -> None:
        self.logger = logger
        self._frames = RateLimit(FRAME_HZ)
        self._images = RateLimit(IMAGE_HZ)
        self._frame = 0
        self._time_s: float | None = None
        self._K: np.ndarray | None = None
        self._stage_seconds: dict[str, float] = {}
        self._stage_ms: dict[str, float] = {}

    def subscribe(self, events: LiveEvents) -> None:
        """Watch a live run: each keyframe snapshot and each frame's step."""
        events.on_snapshot(self.snapshot)
        events.on_step(self.frame)

    def snapshot(self, snapshot: Any) -> None:
        detail = snapshot.detail
        anchor = snapshot.anchor
        if anchor is not None:
            self._K = anchor.K
            colors = detail.image_rgb if detail is not None and detail.image_rgb is not None else anchor.grey
            self.logger.submit(
                KeyframeView(
                    anchor.keyframe_id,
                    self._frame,
                    self._time_s,
                    anchor.world_T_cam,
                    anchor.depth,
                    anchor.conf,
                    anchor.K,
                    colors,
                )
            )
        if detail is None:
            return
        if detail.world_T_keyframes is not None:
            self.logger.submit(MapPoses(self._frame, self._time_s, detail.world_T_keyframes))
        if detail.loop_edges is not None:
            self.logger.submit(LoopEdges(self._frame, self._time_s, detail.loop_edges))
        for stage, seconds in detail.stage_seconds.items():
            spent = seconds - self._stage_seconds.get(stage, 0.0)
            self._stage_ms[f"keyframe_{stage}"] = self._stage_ms.get(f"keyframe_{stage}", 0.0) + 1e3 * spent
        self._stage_seconds = dict(detail.stage_seconds)

    def frame(self, step: FrameStepped) -> None:
        frame, sample = step.frame, step.sample
        self._frame, self._time_s = frame.seq, frame.timestamp_ns * 1e-9
        if not self._frames.due():
            return
        timings = {"frame_loop": 1e3 * step.step_s, **self._stage_ms}
        self._stage_ms = {}
        state = {
            "tracked_points": sample.tracked_points,
            "inliers": sample.inliers,
            "keyframes": step.keyframes,
            "reset_counter": sample.reset_counter,
            "viz_dropped": self.logger.dropped,
        }
        self.logger.submit(
            FrameView(
                frame.seq,
                self._time_s,
                step.world_T_cam,
                quality=sample.quality,
                image_rgb=frame.rgb if self._images.due() else None,
                K=self._K,
                timings_ms=timings,
                state=state,
            )
        )
