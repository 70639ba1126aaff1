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

For live use (`runtime.live`), `step()` returns a small `StepResult`, `keyframe(v)` gives
one keyframe's image, depth, K and Sim(3) pose, and `Slam(..., background_pgo=True)` runs
every PGO in a worker thread (`vista_edge.pgo_worker`): `step()` never waits for it, the
optimised poses are merged at the first `step()` after it finished.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vista_edge.config import SlamConfig, coerce_config
from vista_edge.errors import ModelError
from vista_edge.frontend import EncodedView, Frontend, PairResult
from vista_edge.intrinsics import estimate_shared_intrinsics
from vista_edge.keyframes import FlowKeyframer, Keyframer, StrideKeyframer
from vista_edge.mapping import ViewGraph, split_sim3
from vista_edge.pgo_worker import PgoScheduler
from vista_edge.preprocess import crop_resize, grey
from vista_edge.stage_timer import STAGES, StageTimer

log = logging.getLogger("vista_edge.slam")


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
    last_pgo_seconds: float
    stage_seconds: Mapping[str, float]


def _shared_intrinsics(pair: PairResult) -> np.ndarray:
    return estimate_shared_intrinsics(pair.pts3d_i, pair.conf_i, pair.pts3d_j, pair.conf_j)


class Slam:
    """The pipeline on raw RGB frames; see the module docstring for the call sequence.

    `config` is a `SlamConfig` or a dict of official keys overriding the defaults.
    `total_frames` (recorded input) lets `stride` keyframing cap at `max_view_num` as the
    official does. `retrieval` replaces the loop retrieval chosen by `vocab_path`.
    """

    def __init__(
        self,
        frontend: Frontend,
        config: SlamConfig | Mapping[str, Any] | None = None,
        *,
        total_frames: int | None = None,
        retrieval: object | None = None,
        background_pgo: bool = False,
    ) -> None:
        self.config = coerce_config(config)
        self.frontend = frontend
        self.timer = StageTimer()
        self.keyframer = self._make_keyframer(total_frames)
        self.loop_detector = self._make_loop_detector(retrieval) if self.config.loop_closure else None
        # a view gains neighbour nodes until neighbor_edge_num later views exist: estimate its K after that
        self.graph = ViewGraph(
            self._make_backend() if self.config.pgo else None,
            intrinsics_window=self.config.neighbor_edge_num + 1,
        )
        self.pgo = PgoScheduler(self.graph, background=background_pgo)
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
            return StrideKeyframer(self.config.stride, total_frames, self.config.max_view_num)
        return FlowKeyframer(self.config.flow_thres)

    def _make_loop_detector(self, retrieval: object | None) -> object:
        from vista_edge.loops import BowRetrieval, LoopDetector, TokenRetrieval

        if retrieval is None:
            vocab = self.config.vocab_path
            retrieval = BowRetrieval.from_vocabulary(vocab) if vocab else TokenRetrieval()
        cfg = self.config
        return LoopDetector(
            retrieval,
            neighbor_edge_num=cfg.neighbor_edge_num,
            loop_edge_num=cfg.loop_edge_num,
            loop_dist_min=cfg.loop_dist_min,
            loop_nms=cfg.loop_nms,
            loop_cand_thresh_neighbor=cfg.loop_cand_thresh_neighbor,
        )

    @staticmethod
    def _make_backend() -> object:
        from vista_edge.posegraph import PoseGraph

        return PoseGraph()

    # -- the pipeline -------------------------------------------------------------------------

    def step(self, frame_rgb_u8: np.ndarray, timestamp: float) -> StepResult:
        """Feed one raw (H, W, 3) uint8 RGB frame; returns what happened."""
        frame_index = self._frames
        self._frames += 1
        merged = self.pgo.merge_finished()
        if self._stopped:
            return StepResult(frame_index, False, None, self._latest_pose(), merged, stopped=True)
        with self.timer.stage("load"):  # preprocessing and keyframe selection
            view = crop_resize(frame_rgb_u8)
            grey_view = grey(view)
            is_keyframe = self.keyframer.is_keyframe(frame_index, grey_view)
        if not is_keyframe:
            return StepResult(frame_index, False, None, self._latest_pose(), merged)
        view_id = self._add_keyframe(view, grey_view, float(timestamp), frame_index)
        optimized = merged
        if self.graph.view_count % self.config.pgo_every == 0:
            optimized = self._optimize(full=False) or optimized
        if self.graph.view_count > self.config.max_view_num:
            if self.config.keyframe_detection == "flow_stride":
                log.warning("more than max_view_num=%d keyframes: restarting in stride mode", self.config.max_view_num)
                return StepResult(frame_index, True, view_id, self._latest_pose(), optimized, needs_stride_restart=True)
            log.warning("max_view_num=%d keyframes reached: stopping (raise max_view_num)", self.config.max_view_num)
            optimized = self._optimize(full=False) or optimized
            self._stopped = True
        return StepResult(frame_index, True, view_id, self._latest_pose(), optimized, stopped=self._stopped)

    def _add_keyframe(self, view: np.ndarray, grey_view: np.ndarray, timestamp: float, frame_index: int) -> int:
        if self._timestamps and timestamp <= self._timestamps[-1]:
            timestamp = np.nextafter(self._timestamps[-1], np.inf)  # keep keyframe times strictly increasing
        with self.timer.stage("encoder"):
            encoded = self.frontend.encode(view)
        with self.timer.stage("graph"):
            i = self.graph.add_view()
        self._encoded.append(encoded)
        self._images.append(view)
        self._greys.append(grey_view)
        self._timestamps.append(timestamp)
        self._frame_indices.append(frame_index)
        farthest = max(0, i - self.config.neighbor_edge_num)
        for j in range(farthest, i):
            self._connect(i, j)
        if self.loop_detector is not None:
            with self.timer.stage("loop_detection"):
                self.loop_detector.add_keyframe(i, grey_view, encoded)
                candidates = self.loop_detector.candidates(i)
            for j in candidates[: self.config.loop_edge_num]:
                self._connect(i, j)
        self._complete = i + 1
        return i

    def _connect(self, i: int, j: int) -> bool:
        """One two-view pass (i, j), i > j; adds it to the graph unless rejected."""
        adjacent = i - j == 1
        threshold = self.config.rel_pose_thres
        with self.timer.stage("decoder"):
            pair = self.frontend.associate(
                self._encoded[i], self._encoded[j], min_pose_conf=None if adjacent else threshold
            )
        is_loop = i - j > self.config.neighbor_edge_num
        if pair.conf_ij < threshold and not adjacent:
            self._passes_rejected += 1
            self._loops_rejected += int(is_loop)
            log.debug("reject pass (%d, %d): pose conf %.3f < %.2f", i, j, pair.conf_ij, threshold)
            return False
        if not pair.has_points:
            raise ModelError(f"the frontend skipped the point head of accepted pass ({i}, {j}): fix the frontend")
        with self.timer.stage("graph"):
            self.graph.add_pass(i, j, pair, functools.partial(_shared_intrinsics, pair), is_loop=is_loop)
        if is_loop:
            self._loops_accepted += 1
            self._loop_views.update((i, j))
            log.debug("accept loop edge (%d, %d): pose conf %.3f", i, j, pair.conf_ij)
        else:
            log.debug("accept pass (%d, %d): pose conf %.3f", i, j, pair.conf_ij)
        return True

    def _optimize(self, *, full: bool) -> bool:
        """Windowed (or full) PGO; False when `pgo: false` or nothing to optimise."""
        if not self.config.pgo or not self.graph.node_views:
            return False
        free = None
        if not full:
            first_view = self.graph.view_count - 2 * self.config.pgo_every
            if first_view > 0:
                free = self.graph.window_nodes(first_view, self._loop_views)
        with self.timer.stage("optimisation"):
            self.pgo.run(free)
        self._loop_views.clear()
        return True

    def finish(self) -> None:
        """End of the sequence: wait for a background PGO, then one full PGO (official force_pgo)."""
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
        best = record.best
        return Keyframe(
            view_id=view_id,
            frame_index=self._frame_indices[view_id],
            timestamp=self._timestamps[view_id],
            image_rgb=self._images[view_id],
            grey=self._greys[view_id],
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
            last_pgo_seconds=self.pgo.last_seconds,
            stage_seconds={stage: self.timer.seconds(stage) for stage in STAGES},
        )

    def loop_edges(self) -> list[tuple[int, int]]:
        """Accepted (i, j) view pairs further apart than the neighbour window (for plots)."""
        reach = self.config.neighbor_edge_num
        return [(i, j) for i, partners in self.view_graph().items() for j in partners if i - j > reach]
