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

For live use (`runtime.live`), `Slam(..., live=True)` changes three things. A keyframe's
`step()` does only what tracking needs first — encode it and run its pass with the newest
keyframe, which gives its pointmap — and queues the rest (the other neighbour passes, loop
passes, PGO) as units that `run_deferred()` runs one at a time, so the caller can put the next
keyframe's anchor before them; and there is no `max_view_num` cap. With `background_pgo=True`
every PGO runs in a worker thread (`vista_edge.pgo_worker`): nothing waits for it, the optimised poses are merged at the
first `step()` or `run_deferred()` after it finished, and `stats().loops_merged` counts the loop
edges a merged result covered. `keyframe(v)` gives one keyframe's image, depth, K and Sim(3) pose.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vista_edge.config import SlamConfig, coerce_config
from vista_edge.errors import ModelError
from vista_edge.frontend import EncodedView, Frontend, PairResult
from vista_edge.intrinsics import estimate_shared_intrinsics
from vista_edge.keyframes import FlowKeyframer, Keyframer, StrideKeyframer
from vista_edge.loops.selection import RetrievalRecord
from vista_edge.mapping import ViewGraph, split_sim3
from vista_edge.pass_check import PassCheck
from vista_edge.pgo_worker import PgoScheduler
from vista_edge.preprocess import crop_resize, grey
from vista_edge.spill import Spill, resolve
from vista_edge.stage_timer import STAGES, StageTimer

log = logging.getLogger("vista_edge.slam")
BOOTSTRAP_S = 0.5  # live: a still camera gets its second keyframe (and so its first pointmap) after this
ACTIVE_VIEWS = 60  # keyframes kept in RAM with a spill: the deferred work, the PGO window and the tracker's
LOOP_CONFIRM_VIEWS = 10  # robust: a loop waits this many keyframes for a consistent loop to confirm it
LIVE_OUTLIER_ROUNDS = 3  # robust, live: reweighting rounds per (windowed, background) PGO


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


def _shared_intrinsics(pair: PairResult) -> np.ndarray:
    return estimate_shared_intrinsics(pair.pts3d_i, pair.conf_i, pair.pts3d_j, pair.conf_j)


class Slam:
    """The pipeline on raw RGB frames; see the module docstring for the call sequence.

        `config` is a `SlamConfig` or a dict of official keys overriding the defaults.
        `total_frames` (recorded input) lets `stride` keyframing cap at `max_view_num` as the
        official does. `retrieval` replaces the loop retrieval chosen by `vocab_path`. `live`: see
        the module docstring (anchor pass first, deferred units, no cap); `background_pgo` runs
        every PGO in a worker thread. `pass_check` (live) checks every pass against the tracker's
    odometry (`vista_edge.pass_check`). With a `spill`, keyframes older than the newest
        `active_views` move their arrays into it (`vista_edge.spill`): memory stays flat however
        long the flight. `stream_pgo_every` adds a windowed PGO over the last
        2 x that many keyframes every that many keyframes (live: the poses tracking anchors to are
        optimised ones, not a chain of raw passes between the official `pgo_every` runs).
    """

    def __init__(
        self,
        frontend: Frontend,
        config: SlamConfig | Mapping[str, Any] | None = None,
        *,
        total_frames: int | None = None,
        retrieval: object | None = None,
        live: bool = False,
        background_pgo: bool = False,
        stream_pgo_every: int | None = None,
        spill: Spill | None = None,
        active_views: int = ACTIVE_VIEWS,
        pass_check: PassCheck | None = None,
    ) -> None:
        self.config = coerce_config(config)
        self.pass_check = pass_check
        self.live = live
        self.stream_pgo_every = stream_pgo_every
        self.spill = spill
        self.active_views = active_views
        self._retired = 0  # views below this index live in `spill`
        self._nodes_seen = 0
        self.frontend = frontend
        self.timer = StageTimer()
        self.keyframer = self._make_keyframer(total_frames)
        # what loop retrieval ran, for the summaries; `_make_loop_detector` replaces it
        self.loop_retrieval = RetrievalRecord("none", self.config.vocab_path).to_json()
        self.loop_detector = self._make_loop_detector(retrieval) if self.config.loop_closure else None
        # a view gains neighbour nodes until neighbor_edge_num later views exist: estimate its K after that
        self.graph = ViewGraph(
            self._make_backend() if self.config.pgo else None,
            intrinsics_window=self.config.neighbor_edge_num + 1,
        )
        self.pgo = PgoScheduler(self.graph, background=background_pgo, outliers=self._outlier_model())
        # robust: neighbour passes of the newest keyframe held for their cycle check, loops for PCM
        self._held: list[tuple[int, PairResult]] = []
        self._left_out: list[tuple[int, int]] = []  # passes the consistency checks kept out of the graph
        self._loop_gate = self._make_loop_gate()
        self._deferred: deque[tuple[int, str, Callable[[], None]]] = deque()  # (view, kind, unit) in order
        self._passes_shed = 0
        self._first_pass_conf: list[float] = []  # per view: pose confidence of its first pass
        self._unit_running = False  # a unit interrupted by Ctrl-C leaves its keyframe incomplete
        self._pgo_due = False  # a PGO was due but the background worker was still busy
        self._encoded: list[EncodedView] = []
        self._images: list[np.ndarray] = []
        self._greys: list[np.ndarray] = []
        self._timestamps: list[float] = []
        self._frame_indices: list[int] = []
        self._loop_views: set[int] = set()
        self._frames = 0
        # keyframes whose passes all finished; a Ctrl-C inside a step leaves the last one out
        self._complete = 0
        self._loops_accepted = 0
        self._loops_rejected = 0
        self._passes_rejected = 0
        self._stopped = False

    # -- construction -------------------------------------------------------------------------

    def _make_keyframer(self, total_frames: int | None) -> Keyframer:
        if self.config.keyframe_detection == "stride":
            cap = None if self.live else self.config.max_view_num
            return StrideKeyframer(self.config.stride, total_frames, cap)
        return FlowKeyframer(self.config.flow_thres)

    def _make_loop_detector(self, retrieval: object | None) -> object:
        from vista_edge.loops import LoopDetector
        from vista_edge.loops.selection import choose_retrieval

        if retrieval is None:
            retrieval, record = choose_retrieval(self.config.vocab_path)
        else:
            record = RetrievalRecord(type(retrieval).__name__, None)  # the caller's own
        self.loop_retrieval = record.to_json()
        cfg = self.config
        return LoopDetector(
            retrieval,
            neighbor_edge_num=cfg.neighbor_edge_num,
            loop_edge_num=cfg.loop_edge_num,
            loop_dist_min=cfg.loop_dist_min,
            loop_nms=cfg.loop_nms,
            loop_cand_thresh_neighbor=cfg.loop_cand_thresh_neighbor,
        )

    def _outlier_model(self) -> object | None:
        if not (self.config.robust and self.config.pgo):
            return None
        from vista_edge.posegraph import OutlierModel

        # live: windowed runs come every few keyframes on the robot's cores and each re-weighs
        # its window anyway, so fewer rounds per run
        return OutlierModel(max_rounds=LIVE_OUTLIER_ROUNDS) if self.live else OutlierModel()

    def _make_loop_gate(self) -> object | None:
        if not self.config.robust:
            return None
        from vista_edge.loops.consistency import LoopGate, Thresholds

        return LoopGate(Thresholds(), window=LOOP_CONFIRM_VIEWS)

    @staticmethod
    def _make_backend() -> object:
        from vista_edge.posegraph import PoseGraph

        return PoseGraph()

    # -- the pipeline -------------------------------------------------------------------------

    def step(self, frame_rgb_u8: np.ndarray, timestamp: float) -> StepResult:
        """Feed one raw (H, W, 3) uint8 RGB frame; returns what happened.

        Recorded mode finishes the keyframe (all passes, loops, PGO) here; live mode leaves
        all but its first pass to `run_deferred()`.
        """
        frame_index = self._frames
        self._frames += 1
        merged = self._merge_and_retry_pgo()
        if self._stopped:
            return StepResult(frame_index, False, None, self._latest_pose(), merged, stopped=True)
        with self.timer.stage("load"):  # preprocessing and keyframe selection
            view = crop_resize(frame_rgb_u8)
            grey_view = grey(view)
            is_keyframe = self.keyframer.is_keyframe(frame_index, grey_view) or self._bootstrap(timestamp, grey_view)
        if not is_keyframe:
            return StepResult(frame_index, False, None, self._latest_pose(), merged)
        view_id = self._add_keyframe(view, grey_view, float(timestamp), frame_index)
        if self.live:
            return StepResult(frame_index, True, view_id, self._latest_pose(), merged)
        while self._deferred:
            merged = self.run_deferred() or merged
        if self.graph.view_count > self.config.max_view_num:
            if self.config.keyframe_detection == "flow_stride":
                log.warning("more than max_view_num=%d keyframes: restarting in stride mode", self.config.max_view_num)
                return StepResult(frame_index, True, view_id, self._latest_pose(), merged, needs_stride_restart=True)
            log.warning("max_view_num=%d keyframes reached: stopping (raise max_view_num)", self.config.max_view_num)
            merged = self._optimize(full=False) or merged
            self._stopped = True
        return StepResult(frame_index, True, view_id, self._latest_pose(), merged, stopped=self._stopped)

    def _bootstrap(self, timestamp: float, grey_view: np.ndarray) -> bool:
        """Live: a second keyframe `BOOTSTRAP_S` after the first even if the camera has not moved.

        A keyframe's pointmap comes with its first pass, so the first one needs a partner: on a
        still camera (a drone on its pad) the flow rule would never give it one, and there would
        be no pose at all. A pass of two near-identical views is well posed for the network.
        """
        if not self.live or self.graph.view_count != 1 or timestamp - self._timestamps[0] < BOOTSTRAP_S:
            return False
        if hasattr(self.keyframer, "take"):
            self.keyframer.take(grey_view)
        return True

    def run_deferred(self) -> bool:
        """Run the oldest queued unit of keyframe work (a pass, loop search, PGO); True when poses changed."""
        merged = self._merge_and_retry_pgo()
        if not self._deferred:
            return merged
        _view, _kind, unit = self._deferred.popleft()
        self._unit_running = True
        unit()
        self._unit_running = False
        self._advance_complete()
        return self._merge_and_retry_pgo() or merged

    def shed_deferred_passes(self, max_units: int) -> int:
        """Drop the oldest queued neighbour passes while more than `max_units` units wait; returns how many.

        Live mode under sustained load: a keyframe keeps its first pass (the chain stays
        connected) and its loop search and PGO units; only extra neighbour passes give way.
        """
        shed = 0
        while len(self._deferred) > max_units:
            oldest = next((entry for entry in self._deferred if entry[1] == "pass"), None)
            if oldest is None:
                break
            self._deferred.remove(oldest)
            shed += 1
        self._passes_shed += shed
        self._advance_complete()
        return shed

    def _advance_complete(self) -> None:
        """Keyframes count as complete, in order, once none of their units is queued."""
        waiting = self._deferred[0][0] if self._deferred else self.graph.view_count
        self._complete = max(self._complete, waiting)

    @property
    def deferred_units(self) -> int:
        """Units of keyframe work queued behind the anchor passes (0 in recorded mode between steps)."""
        return len(self._deferred)

    def _merge_and_retry_pgo(self) -> bool:
        """Fold in a finished background PGO; start one that was refused while the worker was busy."""
        merged = self.pgo.merge_finished()
        if self._pgo_due and not self.pgo.busy:
            self._optimize(full=False)
        return merged

    def _add_keyframe(self, view: np.ndarray, grey_view: np.ndarray, timestamp: float, frame_index: int) -> int:
        """Encode the keyframe and run its first pass now; queue its other passes, loops and PGO."""
        if self._timestamps and timestamp <= self._timestamps[-1]:
            timestamp = np.nextafter(self._timestamps[-1], np.inf)  # keep keyframe times strictly increasing
        with self.timer.stage("encoder"):
            encoded = self.frontend.encode(view)
        with self.timer.stage("graph"):
            i = self.graph.add_view()
        if self.pass_check is not None:
            self.pass_check.bind(i)
        self._encoded.append(encoded)
        self._images.append(view)
        self._greys.append(grey_view)
        self._timestamps.append(timestamp)
        self._frame_indices.append(frame_index)
        partners = list(range(max(0, i - self.config.neighbor_edge_num), i))
        if self.live:
            partners.reverse()  # the newest keyframe first: its pass gives tracking the new pointmap
        if partners:
            self._first_pass_conf.append(self._connect(i, partners[0]))
        else:
            self._first_pass_conf.append(1.0)  # the first keyframe defines the world
        for j in partners[1:]:
            self._deferred.append((i, "pass", functools.partial(self._connect, i, j)))
        if self.loop_detector is not None:
            self._deferred.append((i, "loops", functools.partial(self._close_loops, i, grey_view, encoded)))
        if self.graph.view_count % self.config.pgo_every == 0:
            self._deferred.append((i, "pgo", functools.partial(self._optimize, full=False)))
        elif self.stream_pgo_every and self.graph.view_count % self.stream_pgo_every == 0:
            window = 2 * self.stream_pgo_every
            self._deferred.append((i, "pgo", functools.partial(self._optimize, full=False, window=window)))
        self._advance_complete()
        self._retire()
        return i

    def _retire(self) -> None:
        """Move the arrays of keyframes beyond the active window into the spill (also of old views a loop touched)."""
        if self.spill is None:
            return
        limit = self.graph.view_count - self.active_views
        touched = {v for v in self.graph.node_views[self._nodes_seen :] if v < self._retired}
        self._nodes_seen = len(self.graph.node_views)
        for view in [*sorted(touched), *range(self._retired, max(limit, self._retired))]:
            self._spill_view(view)
        self._retired = max(self._retired, limit)

    def _spill_view(self, view: int) -> None:
        keep = self.spill.keep
        self._encoded[view] = keep(self._encoded[view])
        self._images[view], self._greys[view] = keep(self._images[view]), keep(self._greys[view])
        record = self.graph.views[view]
        best = record.best_maps()
        if best is not None and best.intrinsics is not None:
            best.intrinsics()  # estimated now: the pass's pointmaps it holds are freed
        record.first = keep(record.first) if record.first is not None else None
        record.best = keep(record.best) if record.best is not None else None

    def _close_loops(self, i: int, grey_view: np.ndarray, encoded: EncodedView) -> None:
        with self.timer.stage("loop_detection"):
            self.loop_detector.add_keyframe(i, grey_view, encoded)
            candidates = self.loop_detector.candidates(i)
        for j in candidates[: self.config.loop_edge_num]:
            self._connect(i, j)

    def _connect(self, i: int, j: int) -> float:
        """One two-view pass (i, j), i > j; adds it to the graph unless rejected. Returns its pose confidence."""
        adjacent = i - j == 1
        threshold = self.config.rel_pose_thres
        with self.timer.stage("decoder"):
            pair = self.frontend.associate(
                resolve(self._encoded[i]), resolve(self._encoded[j]), min_pose_conf=None if adjacent else threshold
            )
        is_loop = i - j > self.config.neighbor_edge_num
        if pair.conf_ij < threshold and not adjacent:
            self._passes_rejected += 1
            self._loops_rejected += int(is_loop)
            log.debug("reject pass (%d, %d): pose conf %.3f < %.2f", i, j, pair.conf_ij, threshold)
            return float(pair.conf_ij)
        if not pair.has_points:
            raise ModelError(f"the frontend skipped the point head of accepted pass ({i}, {j}): fix the frontend")
        if self.pass_check is not None:
            verdict = self.pass_check.judge(i, j, pair.pose_ij, pair.pts3d_i[..., 2])
            if not verdict.agrees and not adjacent:
                self._passes_rejected += 1
                self._loops_rejected += int(is_loop)
                log.debug("reject pass (%d, %d): %.1f deg off the odometry", i, j, verdict.rotation_deg)
                return float(pair.conf_ij)
            if not verdict.agrees:  # the chain needs the new view's node: placed by the odometry
                self.pass_check.replaced += 1
                pair = dataclasses.replace(pair, pose_ij=verdict.pose_ij.astype(pair.pose_ij.dtype))
        if self._loop_gate is not None and is_loop:
            self._offer_loop(i, j, pair)
        elif self._loop_gate is not None and not self.live:
            self._hold_neighbour(i, j, pair)
        else:
            self._insert(i, j, pair, is_loop)
        return float(pair.conf_ij)

    def _hold_neighbour(self, i: int, j: int, pair: PairResult) -> None:
        """Robust, recorded: hold view i's neighbour passes; after the last (j = i-1) keep the consistent ones.

        Passes are added in their official order; one that disagrees with the view's other passes
        is left out (`vista_edge.loops.consistency.check_neighbours`), so a wrong first pass never
        places the view (and every view chained after it).
        """
        from vista_edge.loops.consistency import check_neighbours

        self._held.append((j, pair))
        if j != i - 1:
            return
        held, self._held = self._held, []
        with self.timer.stage("graph"):
            placed = [self.graph.implied_pose(i, partner, partner_pair) for partner, partner_pair in held]
            keep = check_neighbours([p for p, _ in placed], [d for _, d in placed], self._loop_gate.thresholds)
        for (partner, partner_pair), kept in zip(held, keep, strict=True):
            if kept:
                self._insert(i, partner, partner_pair, False)
            else:
                self._left_out.append((i, partner))
                log.debug("leave out pass (%d, %d): it disagrees with the view's other passes", i, partner)

    def _offer_loop(self, i: int, j: int, pair: PairResult) -> None:
        """Robust: a loop enters the graph once a nearby loop agrees with it (PCM), or when it needs no correction."""
        gate = self._loop_gate
        with self.timer.stage("graph"):
            placement, depth = self.graph.implied_pose(i, j, pair)
            current = self.graph.node_poses[self.graph.views[i].nodes[0]]
            ready = gate.offer(i, j, placement, current, depth, (i, j, pair))
        for loop_i, loop_j, loop_pair in ready:
            self._insert(loop_i, loop_j, loop_pair, True)
        self._expire_loops(i)

    def _expire_loops(self, newest_view: int | None) -> None:
        """Unconfirmed loops older than the window (all, at the end) are left out."""
        for loop in self._loop_gate.expire(newest_view):
            self._left_out.append((loop.i, loop.j))
            log.debug("leave out loop (%d, %d): no loop agreed with it", loop.i, loop.j)

    def _insert(self, i: int, j: int, pair: PairResult, is_loop: bool) -> None:
        """Add an accepted pass (i, j) to the graph."""
        with self.timer.stage("graph"):
            self.graph.add_pass(i, j, pair, functools.partial(_shared_intrinsics, pair), is_loop=is_loop)
        if is_loop:
            self._loops_accepted += 1
            self._loop_views.update((i, j))
            log.debug("accept loop edge (%d, %d): pose conf %.3f", i, j, pair.conf_ij)
        else:
            log.debug("accept pass (%d, %d): pose conf %.3f", i, j, pair.conf_ij)

    def _optimize(self, *, full: bool, window: int | None = None) -> bool:
        """Windowed (or full) PGO; False when `pgo: false`, nothing to optimise, or the worker is busy.

        A background run refused because one is still running is retried at the next step,
        and the loop views stay in its window until a run that includes them has started.
        """
        if not self.config.pgo or not self.graph.node_views:
            return False
        free = None
        if not full:
            first_view = self.graph.view_count - (window or 2 * self.config.pgo_every)
            if first_view > 0:
                free = self.graph.window_nodes(first_view, self._loop_views)
        with self.timer.stage("optimisation"):
            started = self.pgo.run(free, loops=self._loops_accepted)
        self._pgo_due = not started
        if started:
            self._loop_views.clear()
        return started

    def finish(self) -> None:
        """End of the sequence: the queued work, then one full PGO (official force_pgo).

        A unit cut short by Ctrl-C leaves its keyframe out and drops the queue behind it.
        """
        if self._unit_running:
            self._deferred.clear()
        while self._deferred:
            self.run_deferred()
        if self._loop_gate is not None:
            self._expire_loops(None)
        self.pgo.wait()
        if self.graph.edge_count > self.pgo.edges_at_last_full_run or self._loop_views:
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
        return self._first_pass_conf[view_id]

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
        timestamps = np.asarray(self._timestamps[: self._complete], dtype=np.float64)
        return timestamps, np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)

    @property
    def keyframe_count(self) -> int:
        """Keyframes fully processed (all their passes done)."""
        return self._complete

    def keyframe(self, view_id: int) -> Keyframe:
        """Everything known about keyframe `view_id` (0-based, in order of arrival)."""
        record = self.graph.views[view_id]
        best = record.best_maps()
        return Keyframe(
            view_id=view_id,
            frame_index=self._frame_indices[view_id],
            timestamp=self._timestamps[view_id],
            image_rgb=resolve(self._images[view_id]),
            grey=resolve(self._greys[view_id]),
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
        return SlamStats(
            frames=self._frames,
            keyframes=self._complete,
            loops_accepted=self._loops_accepted,
            loops_rejected=self._loops_rejected,
            passes_rejected=self._passes_rejected,
            pgo_runs=self.pgo.runs,
            loops_merged=self.pgo.loops_merged,
            deferred_units=len(self._deferred),
            passes_shed=self._passes_shed,
            last_pgo_seconds=self.pgo.last_seconds,
            stage_seconds={stage: self.timer.seconds(stage) for stage in STAGES},
        )

    def pass_outcomes(self) -> list[tuple[int, int, float]]:
        """(i, j, weight) of every pass that passed the confidence test: 0 when a consistency check left it
        out, else the outlier weight the last PGO covering it gave (1 = full weight, also when robust is off).
        """
        weights = self.graph.backend.outlier_weights() if self.graph.backend is not None else None
        kept = [(i, j, 1.0 if weights is None else float(weights[edge])) for i, j, edge in self.graph.pass_edges]
        return kept + [(i, j, 0.0) for i, j in self._left_out]

    def robust_summary(self) -> dict[str, int | bool]:
        """What the robust graph did, for summary.json: passes left out by the checks, down-weighted by PGO."""
        loop_reach = self.config.neighbor_edge_num
        left_loops = sum(i - j > loop_reach for i, j in self._left_out)
        weights = np.array([w for _, _, w in self.pass_outcomes()[: len(self.graph.pass_edges)]])
        reject = 0.1
        if self.pgo.outliers is not None:
            reject = self.pgo.outliers.reject_weight
        return {
            "enabled": self.config.robust,
            "inconsistent_neighbour_passes": len(self._left_out) - left_loops,
            "inconsistent_loops": left_loops,
            "pgo_downweighted_passes": int(np.sum(weights < 1.0)),
            "pgo_rejected_passes": int(np.sum(weights < reject)),
        }

    def loop_edges(self) -> list[tuple[int, int]]:
        """Accepted (i, j) view pairs further apart than the neighbour window (for plots)."""
        reach = self.config.neighbor_edge_num
        return [(i, j) for i, partners in self.view_graph().items() for j in partners if i - j > reach]
