"""`Slam`: the ViSTA-SLAM pipeline, one raw frame at a time (official OnlineSLAM.step + run.py).

    slam = Slam(frontend, {"keyframe_detection": "stride", "stride": 3})
    for rgb, t in frames:
        slam.step(rgb, t)
    slam.finish()
    timestamps, poses = slam.trajectory()   # keyframes, (N, 4, 4) camera->world

Per frame: preprocess (224 crop, grey), keyframe decision. Per keyframe: encode once,
neighbour passes j = i-N … i-1 (non-adjacent pairs under `rel_pose_thres` are rejected
with the point head skipped), loop candidates verified by the same test, PGO every
`pgo_every` keyframes on the last 2·pgo_every views plus every node of loop-related views
(the official code forgets those unless verbose), and a full PGO in `finish()`.

For live use (`runtime.live`), `Slam(frontend, config, SchedulingPolicy.live(...))`: a keyframe's
`step()` does only what tracking needs first — encode it and run its pass with the newest
keyframe, which gives its pointmap — and queues the rest (the other neighbour passes, loop
passes, PGO) as `WorkUnit`s that `run_deferred()` runs one at a time, so the caller can put the
next keyframe's anchor before them (`vista_edge.slam.policy` lists every difference). With
`background_pgo` every PGO runs in a worker thread (`vista_edge.pgo_worker`): nothing waits for
it, the optimised poses are merged at the first `step()` or `run_deferred()` after it finished,
and `stats().loops_merged` counts the loop edges a merged result covered. `keyframe(v)` gives one
keyframe's image, depth, K and Sim(3) pose.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from typing import Any

import numpy as np

from vista_edge.config import SlamConfig, coerce_config
from vista_edge.frontend import EncodedView, Frontend
from vista_edge.loops.selection import RetrievalRecord
from vista_edge.mapping import ViewGraph, split_sim3
from vista_edge.pass_check import PassCheck
from vista_edge.pgo_worker import PgoScheduler
from vista_edge.preprocess import crop_resize, grey
from vista_edge.slam.parts import make_keyframer, make_loop_detector, make_outlier_model
from vista_edge.slam.passes import PassIntake
from vista_edge.slam.policy import SchedulingPolicy
from vista_edge.slam.results import Keyframe, SlamStats, StepResult
from vista_edge.slam.retire import Retirement
from vista_edge.slam.store import KeyframeStore
from vista_edge.slam.work import WorkKind, WorkQueue
from vista_edge.spill import Spill, resolve
from vista_edge.stage_timer import STAGES, StageTimer

log = logging.getLogger("vista_edge.slam")


class Slam:
    """The pipeline on raw RGB frames; see the module docstring for the call sequence.

    `config` is a `SlamConfig` or a dict of official keys overriding the defaults; `policy` the
    schedule (default: recorded). `total_frames` (recorded input) lets `stride` keyframing cap at
    `max_view_num` as the official does. `retrieval` replaces the loop retrieval chosen by
    `vocab_path`. `pass_check` (live) checks every pass against the tracker's odometry
    (`vista_edge.pass_check`). With a `spill`, keyframes older than the newest
    `policy.active_views` move their arrays into it (`vista_edge.spill`): memory stays flat
    however long the flight.
    """

    def __init__(
        self,
        frontend: Frontend,
        config: SlamConfig | Mapping[str, Any] | None = None,
        policy: SchedulingPolicy | None = None,
        *,
        total_frames: int | None = None,
        retrieval: object | None = None,
        spill: Spill | None = None,
        pass_check: PassCheck | None = None,
    ) -> None:
        self.config = coerce_config(config)
        self.policy = policy if policy is not None else SchedulingPolicy.recorded()
        self.frontend, self.pass_check, self.spill = frontend, pass_check, spill
        self.timer = StageTimer()
        self.keyframes = KeyframeStore()
        self.keyframer = make_keyframer(self.config, self.policy, total_frames)
        # what loop retrieval ran, for the summaries
        self.loop_retrieval = RetrievalRecord("none", self.config.vocab_path).to_json()
        self.loop_detector = None
        if self.config.loop_closure:
            self.loop_detector, self.loop_retrieval = make_loop_detector(self.config, retrieval)
        # a view gains neighbour nodes until neighbor_edge_num later views exist: estimate its K after that
        self.graph = ViewGraph(
            self._make_backend() if self.config.pgo else None,
            intrinsics_window=self.config.neighbor_edge_num + 1,
        )
        outliers = make_outlier_model(self.config, self.policy)
        self.pgo = PgoScheduler(self.graph, background=self.policy.background_pgo, outliers=outliers)
        self.passes = PassIntake(
            frontend,
            self.keyframes,
            self.graph,
            self.timer,
            self.config,
            pass_check=pass_check,
            check_neighbour_cycles=self.policy.check_neighbour_cycles,
        )
        self._retirement = None
        if spill is not None:
            self._retirement = Retirement(spill, self.policy.active_views, self.keyframes, self.graph)
        self._work = WorkQueue()
        self._passes_shed = 0
        self._pgo_due = False  # a PGO was due but the background worker was still busy
        self._frames = 0
        # keyframes whose passes all finished; a Ctrl-C inside a step leaves the last one out
        self._complete = 0
        self._stopped = False

    @staticmethod
    def _make_backend() -> object:
        """The pose-graph backend (a method, so tests can record what the pipeline asks of it)."""
        from vista_edge.posegraph import PoseGraph

        return PoseGraph()

    # -- the pipeline -------------------------------------------------------------------------

    def step(self, frame_rgb_u8: np.ndarray, timestamp: float) -> StepResult:
        """Feed one raw (H, W, 3) uint8 RGB frame; returns what happened.

        The recorded policy finishes the keyframe (all passes, loops, PGO) here; with
        `defer_work` all but its first pass is left to `run_deferred()`.
        """
        frame_index = self._frames
        self._frames += 1
        merged = self._merge_and_retry_pgo()
        if self._stopped:
            return StepResult(frame_index, False, None, self._latest_pose(), merged, stopped=True)
        with self.timer.stage("load"):  # preprocessing and keyframe selection
            view = crop_resize(frame_rgb_u8)
            grey_view = grey(view)
            is_keyframe = self.keyframer.is_keyframe(frame_index, grey_view) or self._still_camera(timestamp, grey_view)
        if not is_keyframe:
            return StepResult(frame_index, False, None, self._latest_pose(), merged)
        view_id = self._add_keyframe(view, grey_view, float(timestamp), frame_index)
        if not self.policy.defer_work:
            while self._work:
                merged = self.run_deferred() or merged
        if self.policy.cap_at_max_view_num and self.graph.view_count > self.config.max_view_num:
            if self.config.keyframe_detection == "flow_stride":
                log.warning("more than max_view_num=%d keyframes: restarting in stride mode", self.config.max_view_num)
                return StepResult(frame_index, True, view_id, self._latest_pose(), merged, needs_stride_restart=True)
            log.warning("max_view_num=%d keyframes reached: stopping (raise max_view_num)", self.config.max_view_num)
            merged = self._optimize(full=False) or merged
            self._stopped = True
        return StepResult(frame_index, True, view_id, self._latest_pose(), merged, stopped=self._stopped)

    def _still_camera(self, timestamp: float, grey_view: np.ndarray) -> bool:
        """A second keyframe `policy.still_camera_keyframe_s` after the first even if the camera has not moved.

        A keyframe's pointmap comes with its first pass, so the first one needs a partner: on a
        still camera (a drone on its pad) the flow rule would never give it one, and there would
        be no pose at all. A pass of two near-identical views is well posed for the network.
        """
        wait = self.policy.still_camera_keyframe_s
        if wait is None or self.graph.view_count != 1 or timestamp - self.keyframes[0].timestamp < wait:
            return False
        self.keyframer.take(grey_view)
        return True

    def run_deferred(self) -> bool:
        """Run the oldest queued unit of keyframe work (a pass, loop search, PGO); True when poses changed."""
        merged = self._merge_and_retry_pgo()
        if not self._work:
            return merged
        self._work.run_next()
        self._advance_complete()
        return self._merge_and_retry_pgo() or merged

    def shed_deferred_passes(self, max_units: int) -> int:
        """Drop the oldest queued neighbour passes while more than `max_units` units wait; returns how many.

        Live under sustained load: a keyframe keeps its first pass (the chain stays connected)
        and its loop search and PGO units; only extra neighbour passes give way.
        """
        shed = self._work.shed(WorkKind.PASS, max_units)
        self._passes_shed += shed
        self._advance_complete()
        return shed

    def _advance_complete(self) -> None:
        """Keyframes count as complete, in order, once none of their units is queued."""
        self._complete = max(self._complete, self._work.first_view(default=self.graph.view_count))

    @property
    def deferred_units(self) -> int:
        """Units of keyframe work queued behind the anchor passes (0 in recorded mode between steps)."""
        return len(self._work)

    def _merge_and_retry_pgo(self) -> bool:
        """Fold in a finished background PGO; start one that was refused while the worker was busy."""
        merged = self.pgo.merge_finished()
        if self._pgo_due and not self.pgo.busy:
            self._optimize(full=False)
        return merged

    def _add_keyframe(self, view: np.ndarray, grey_view: np.ndarray, timestamp: float, frame_index: int) -> int:
        """Encode the keyframe and run its first pass now; queue its other passes, loops and PGO."""
        with self.timer.stage("encoder"):
            encoded = self.frontend.encode(view)
        with self.timer.stage("graph"):
            i = self.graph.add_view()
        if self.pass_check is not None:
            self.pass_check.bind(i)
        self.keyframes.add(frame_index, timestamp, view, grey_view, encoded)
        partners = list(range(max(0, i - self.config.neighbor_edge_num), i))
        if self.policy.first_pass_with_newest:
            partners.reverse()  # the newest keyframe first: its pass gives tracking the new pointmap
        # the first keyframe defines the world: its "pass" is certain
        self.keyframes.set_first_pass_conf(i, self.passes.connect(i, partners[0]) if partners else 1.0)
        for j in partners[1:]:
            self._work.add(i, WorkKind.PASS, functools.partial(self.passes.connect, i, j))
        self._queue_loops_and_pgo(i, grey_view, encoded)
        self._advance_complete()
        if self._retirement is not None:
            self._retirement.retire()
        return i

    def _queue_loops_and_pgo(self, i: int, grey_view: np.ndarray, encoded: EncodedView) -> None:
        """Queue keyframe i's loop search, and the official windowed PGO or the policy's streamed one when due."""
        if self.loop_detector is not None:
            self._work.add(i, WorkKind.LOOPS, functools.partial(self._close_loops, i, grey_view, encoded))
        every = self.policy.stream_pgo_every
        if self.graph.view_count % self.config.pgo_every == 0:
            self._work.add(i, WorkKind.PGO, functools.partial(self._optimize, full=False))
        elif every and self.graph.view_count % every == 0:
            self._work.add(i, WorkKind.PGO, functools.partial(self._optimize, full=False, window=2 * every))

    def _close_loops(self, i: int, grey_view: np.ndarray, encoded: EncodedView) -> None:
        with self.timer.stage("loop_detection"):
            self.loop_detector.add_keyframe(i, grey_view, encoded)
            candidates = self.loop_detector.candidates(i)
        for j in candidates[: self.config.loop_edge_num]:
            self.passes.connect(i, j)

    def _optimize(self, *, full: bool, window: int | None = None) -> bool:
        """Windowed (or full) PGO; False when `pgo: false`, nothing to optimise, or the worker is busy.

        A background run refused because one is still running is retried at the next step,
        and the loop views stay in its window until a run that includes them has started.
        """
        if not self.config.pgo or not self.graph.node_views:
            return False
        free = None
        loop_views = self.passes.loop_views
        if not full:
            first_view = self.graph.view_count - (window or 2 * self.config.pgo_every)
            if first_view > 0:
                free = self.graph.window_nodes(first_view, loop_views)
        with self.timer.stage("optimisation"):
            started = self.pgo.run(free, loops=self.passes.loops_accepted)
        self._pgo_due = not started
        if started:
            loop_views.clear()
        return started

    def finish(self) -> None:
        """End of the sequence: the queued work, then one full PGO (official force_pgo).

        A unit cut short by Ctrl-C leaves its keyframe out and drops the queue behind it.
        """
        if self._work.interrupted:
            self._work.clear()
        while self._work:
            self.run_deferred()
        if self.passes.loop_gate is not None:
            self.passes.expire_loops(None)
        self.pgo.wait()
        if self.graph.edge_count > self.pgo.edges_at_last_full_run or self.passes.loop_views:
            self._optimize(full=True)
            self.pgo.wait()
        self.pgo.close()

    # -- results ------------------------------------------------------------------------------

    def _latest_pose(self) -> np.ndarray | None:
        if not self._complete:
            return None
        return split_sim3(self.graph.best_pose(self._complete - 1))[0]

    def first_pass_confidence(self, view_id: int) -> float:
        """The network's pose confidence of the view's first pass (how far its first node's pose can be trusted)."""
        return self.keyframes[view_id].first_pass_conf

    def first_node_pose(self, view_id: int) -> np.ndarray:
        """Sim(3) world_T_cam of the view's first node — the node whose pointmap a live anchor carries.

        A view's best node can change as later passes add nodes, each in its own pass's units;
        a pointmap must be placed with the pose of the node it came from.
        """
        nodes = self.graph.views[view_id].nodes
        return self.graph.node_poses[nodes[0]] if nodes else np.eye(4)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Keyframe timestamps (N,) and camera->world SE(3) poses (N, 4, 4) of the best nodes."""
        poses = [split_sim3(self.graph.best_pose(v))[0] for v in range(self._complete)]
        return self.keyframes.timestamps(self._complete), np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)

    @property
    def keyframe_count(self) -> int:
        """Keyframes fully processed (all their passes done)."""
        return self._complete

    def keyframe(self, view_id: int) -> Keyframe:
        """Everything known about keyframe `view_id` (0-based, in order of arrival)."""
        best = self.graph.views[view_id].best_maps()
        record = self.keyframes[view_id]
        return Keyframe(
            view_id=view_id,
            frame_index=record.frame_index,
            timestamp=record.timestamp,
            image_rgb=resolve(record.image_rgb),
            grey=resolve(record.grey),
            depth=None if best is None else best.depth,
            conf=None if best is None else best.conf,
            K=None if best is None else best.K,
            world_T_cam_sim3=self.graph.best_pose(view_id),
        )

    def view_graph(self) -> dict[int, list[int]]:
        """The official view graph: keyframe -> partner keyframe of each of its nodes (complete keyframes)."""
        complete = self._complete
        return {
            v: [p for p in partners if p < complete]
            for v, partners in self.graph.view_partners().items()
            if v < complete
        }

    def stats(self) -> SlamStats:
        passes = self.passes
        return SlamStats(
            frames=self._frames,
            keyframes=self._complete,
            loops_accepted=passes.loops_accepted,
            loops_rejected=passes.loops_rejected,
            passes_rejected=passes.passes_rejected,
            pgo_runs=self.pgo.runs,
            loops_merged=self.pgo.loops_merged,
            deferred_units=len(self._work),
            passes_shed=self._passes_shed,
            last_pgo_seconds=self.pgo.last_seconds,
            stage_seconds={stage: self.timer.seconds(stage) for stage in STAGES},
        )

    def pass_outcomes(self) -> list[tuple[int, int, float]]:
        """(i, j, weight) of every pass that passed the confidence test (`PassIntake.outcomes`)."""
        return self.passes.outcomes()

    def robust_summary(self) -> dict[str, int | bool]:
        """What the robust graph did, for summary.json: passes left out by the checks, down-weighted by PGO."""
        outliers = self.pgo.outliers
        return self.passes.robust_summary(0.1 if outliers is None else outliers.reject_weight)

    def loop_edges(self) -> list[tuple[int, int]]:
        """Accepted (i, j) view pairs further apart than the neighbour window (for plots)."""
        reach = self.config.neighbor_edge_num
        return [(i, j) for i, partners in self.view_graph().items() for j in partners if i - j > reach]
