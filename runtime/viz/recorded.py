"""A recorded run's steps as view events (`vista-edge --tum DIR --viz …`), built on the run's thread.

A keyframe is shown once it has a node (keyframe 0 gets one from keyframe 1's pass), with its
best node's depth map and Sim(3) pose — what the output folder holds. A later pass can make
another node the best: the keyframe is shown again with that node's maps (checked for the
newest keyframes at every keyframe, for all of them after a pose-graph run), so the final
recording is the output folder's map. Every pose-graph run (and the final one) re-logs the
poses and the map snaps. Loop edges are re-read only when the count of accepted loops moved.
Per-frame events are rate-limited to `FRAME_HZ`. A keyframe dropped while the view was behind
is sent again with the final map, which waits for the view (`FINAL_WAIT_S` at most).
"""

from __future__ import annotations

import time
from typing import Any

from runtime.viz.events import FrameView, KeyframeView, LoopEdges, MapPoses, Restart
from runtime.viz.logger import RateLimit, VizLogger

FRAME_HZ = 15.0
FINAL_WAIT_S = 60.0  # after the output folder is written: how long the final map may wait for the view


class RecordedViz:
    """`step(slam, result)` from the run's `on_step`, `finish(slam)` after the final PGO."""

    def __init__(self, logger: VizLogger) -> None:
        self.logger = logger
        self._rate = RateLimit(FRAME_HZ)
        self._slam: Any = None
        self._nodes: list[int] = []  # per shown keyframe: the best node whose maps the view has
        self._loops = 0
        self._stage_seconds: dict[str, float] = {}
        self._time_s: float | None = None
        self._deadline: float | None = None  # set in finish: submits wait for room until then

    def step(self, slam: Any, result: Any) -> None:
        frame = result.frame_index
        if slam is not self._slam:
            if self._slam is not None:
                self.logger.submit(Restart(frame, self._time_s))
            self._slam, self._nodes, self._loops = slam, [], 0
        image = K = None
        if result.is_keyframe:
            keyframe = slam.keyframe(result.view_id)
            image, K, self._time_s = keyframe.image_rgb, keyframe.K, keyframe.timestamp
            recent = range(max(0, len(self._nodes) - slam.config.neighbor_edge_num), len(self._nodes))
            self._show(slam, frame, recent)
            loops = slam.stats().loops_accepted
            if loops != self._loops:
                self._loops = loops
                self.logger.submit(LoopEdges(frame, self._time_s, tuple(slam.loop_edges())))
        if result.optimized:
            self._snap(slam, frame)
        if result.is_keyframe or self._rate.due():
            self.logger.submit(
                FrameView(frame, self._time_s, result.world_T_cam, image_rgb=image, K=K, **self._series(slam))
            )

    def finish(self, slam: Any) -> None:
        """After the output folder is written: every keyframe with its final maps and pose (also those
        dropped while the view was behind), every loop edge — waiting for the view, within a bound."""
        self.logger.run_done()  # the view catches up at normal priority
        self._deadline = time.monotonic() + FINAL_WAIT_S
        frame = max(slam.stats().frames - 1, 0)
        self._snap(slam, frame)
        self._submit(LoopEdges(frame, self._time_s, tuple(slam.loop_edges())))
        poses = slam.trajectory()[1]
        self._submit(FrameView(frame, self._time_s, poses[-1] if len(poses) else None, **self._series(slam)))

    def _submit(self, event: Any) -> bool:
        wait_s = 0.0 if self._deadline is None else max(self._deadline - time.monotonic(), 0.0)
        return self.logger.submit(event, wait_s)

    def _show(self, slam: Any, frame: int, recheck: range) -> None:
        """Keyframes whose best node changed among `recheck`, then those that got their first node, in order."""
        views = slam.graph.views
        for view in recheck:
            if views[view].best_node != self._nodes[view]:
                self._submit_keyframe(slam, view, frame)
        while len(self._nodes) < slam.keyframe_count and views[len(self._nodes)].best_node >= 0:
            self._nodes.append(-1)
            self._submit_keyframe(slam, len(self._nodes) - 1, frame)

    def _submit_keyframe(self, slam: Any, view: int, frame: int) -> None:
        """Keyframe `view` with its best node's maps, logged at `frame` (when the view learns of them)."""
        keyframe = slam.keyframe(view)
        shown = self._submit(
            KeyframeView(
                view,
                frame,
                self._time_s,
                keyframe.world_T_cam_sim3.copy(),
                keyframe.depth,
                keyframe.conf,
                keyframe.K,
                keyframe.image_rgb,
            )
        )
        self._nodes[view] = slam.graph.views[view].best_node if shown else -1  # dropped: sent again later

    def _snap(self, slam: Any, frame: int) -> None:
        self._show(slam, frame, range(len(self._nodes)))
        poses = {view: slam.graph.best_pose(view).copy() for view in range(len(self._nodes))}
        self._submit(MapPoses(frame, self._time_s, poses))

    def _series(self, slam: Any) -> dict[str, Any]:
        """Milliseconds per stage since the last frame event, and the run's counters."""
        stats = slam.stats()
        before = self._stage_seconds
        timings = {stage: 1e3 * (seconds - before.get(stage, 0.0)) for stage, seconds in stats.stage_seconds.items()}
        self._stage_seconds = dict(stats.stage_seconds)
        state = {"keyframes": stats.keyframes, "loops_accepted": stats.loops_accepted, "pgo_runs": stats.pgo_runs}
        robust = slam.robust_summary()  # wrong passes left out by the checks, down-weighted by the PGO
        state["passes_left_out"] = robust["inconsistent_neighbour_passes"] + robust["inconsistent_loops"]
        state["pgo_rejected_passes"] = robust["pgo_rejected_passes"]
        return {"timings_ms": timings, "state": state}
