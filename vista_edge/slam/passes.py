"""Which two-view passes enter the graph: the network's confidence, the odometry, the robust checks.

A pass (i, j), i > j, is run by the frontend and then, in order:
- rejected when its pose confidence is under `rel_pose_thres` (never the adjacent pass, which
  keeps the chain connected; the point head is skipped for a rejected one);
- live, with a `PassCheck`: rejected when it contradicts the tracker's odometry, or for the
  adjacent pass placed by the odometry instead;
- robust: a loop pass waits for a nearby loop that agrees with it (PCM, `LoopGate`); with
  `check_neighbour_cycles` a view's neighbour passes wait for its last one and one that
  disagrees with the others is left out (`check_neighbours`);
- added to the `ViewGraph` (`loop_views` remembers the views a loop touched for the next PGO).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from typing import Any

import numpy as np

from vista_edge.config import SlamConfig
from vista_edge.errors import ModelError
from vista_edge.frontend import Frontend, PairResult
from vista_edge.intrinsics import estimate_shared_intrinsics
from vista_edge.mapping import ViewGraph
from vista_edge.pass_check import PassCheck
from vista_edge.slam.store import KeyframeStore
from vista_edge.stage_timer import StageTimer

log = logging.getLogger("vista_edge.slam")
LOOP_CONFIRM_VIEWS = 10  # robust: a loop waits this many keyframes for a consistent loop to confirm it


def _shared_intrinsics(pair: PairResult) -> np.ndarray:
    return estimate_shared_intrinsics(pair.pts3d_i, pair.conf_i, pair.pts3d_j, pair.conf_j)


class PassIntake:
    """Runs passes between stored keyframes and files each as rejected, held, left out or in the graph.

    Counters (`loops_accepted`, `loops_rejected`, `passes_rejected`) and `left_out` (the (i, j)
    the consistency checks kept out) feed the summaries.
    """

    def __init__(
        self,
        frontend: Frontend,
        keyframes: KeyframeStore,
        graph: ViewGraph,
        timer: StageTimer,
        config: SlamConfig,
        *,
        pass_check: PassCheck | None,
        check_neighbour_cycles: bool,
    ) -> None:
        self.frontend, self.keyframes, self.graph, self.timer, self.config = frontend, keyframes, graph, timer, config
        self.pass_check = pass_check
        self.check_neighbour_cycles = check_neighbour_cycles
        self.loop_gate = _make_loop_gate(config)
        self.held: list[tuple[int, PairResult]] = []  # robust: neighbour passes of the newest keyframe
        self.left_out: list[tuple[int, int]] = []
        self.loop_views: set[int] = set()  # views of loops accepted since the last PGO started
        self.loops_accepted = self.loops_rejected = self.passes_rejected = 0

    def connect(self, i: int, j: int) -> float:
        """One two-view pass (i, j), i > j; adds it to the graph unless rejected. Returns its pose confidence."""
        adjacent = i - j == 1
        threshold = self.config.rel_pose_thres
        with self.timer.stage("decoder"):
            pair = self.frontend.associate(
                self.keyframes.encoded(i), self.keyframes.encoded(j), min_pose_conf=None if adjacent else threshold
            )
        is_loop = i - j > self.config.neighbor_edge_num
        if pair.conf_ij < threshold and not adjacent:
            self._reject(is_loop)
            log.debug("reject pass (%d, %d): pose conf %.3f < %.2f", i, j, pair.conf_ij, threshold)
            return float(pair.conf_ij)
        if not pair.has_points:
            raise ModelError(f"the frontend skipped the point head of accepted pass ({i}, {j}): fix the frontend")
        if self.pass_check is not None:
            checked = self._check_odometry(i, j, pair, adjacent, is_loop)
            if checked is None:
                return float(pair.conf_ij)
            pair = checked
        if self.loop_gate is not None and is_loop:
            self._offer_loop(i, j, pair)
        elif self.loop_gate is not None and self.check_neighbour_cycles:
            self._hold_neighbour(i, j, pair)
        else:
            self._insert(i, j, pair, is_loop)
        return float(pair.conf_ij)

    def _reject(self, is_loop: bool) -> None:
        self.passes_rejected += 1
        self.loops_rejected += int(is_loop)

    def _check_odometry(self, i: int, j: int, pair: PairResult, adjacent: bool, is_loop: bool) -> PairResult | None:
        """The pass as the odometry lets it in: None when rejected, the odometry's pose when it must be placed."""
        verdict = self.pass_check.judge(i, j, pair.pose_ij, pair.pts3d_i[..., 2])
        if not verdict.agrees and not adjacent:
            self._reject(is_loop)
            log.debug("reject pass (%d, %d): %.1f deg off the odometry", i, j, verdict.rotation_deg)
            return None
        if not verdict.agrees:  # the chain needs the new view's node: placed by the odometry
            self.pass_check.replaced += 1
            pair = dataclasses.replace(pair, pose_ij=verdict.pose_ij.astype(pair.pose_ij.dtype))
        return pair

    def _hold_neighbour(self, i: int, j: int, pair: PairResult) -> None:
        """Robust, recorded: hold view i's neighbour passes; after the last (j = i-1) keep the consistent ones.

        Passes are added in their official order; one that disagrees with the view's other passes
        is left out (`vista_edge.loops.consistency.check_neighbours`), so a wrong first pass never
        places the view (and every view chained after it).
        """
        from vista_edge.loops.consistency import check_neighbours

        self.held.append((j, pair))
        if j != i - 1:
            return
        held, self.held = self.held, []
        with self.timer.stage("graph"):
            placed = [self.graph.implied_pose(i, partner, partner_pair) for partner, partner_pair in held]
            keep = check_neighbours([p for p, _ in placed], [d for _, d in placed], self.loop_gate.thresholds)
        for (partner, partner_pair), kept in zip(held, keep, strict=True):
            if kept:
                self._insert(i, partner, partner_pair, False)
            else:
                self.left_out.append((i, partner))
                log.debug("leave out pass (%d, %d): it disagrees with the view's other passes", i, partner)

    def _offer_loop(self, i: int, j: int, pair: PairResult) -> None:
        """Robust: a loop enters the graph once a nearby loop agrees with it (PCM), or when it needs no correction."""
        with self.timer.stage("graph"):
            placement, depth = self.graph.implied_pose(i, j, pair)
            current = self.graph.node_poses[self.graph.views[i].nodes[0]]
            ready = self.loop_gate.offer(i, j, placement, current, depth, (i, j, pair))
        for loop_i, loop_j, loop_pair in ready:
            self._insert(loop_i, loop_j, loop_pair, True)
        self.expire_loops(i)

    def expire_loops(self, newest_view: int | None) -> None:
        """Unconfirmed loops older than the window (all, at the end) are left out."""
        for loop in self.loop_gate.expire(newest_view):
            self.left_out.append((loop.i, loop.j))
            log.debug("leave out loop (%d, %d): no loop agreed with it", loop.i, loop.j)

    def _insert(self, i: int, j: int, pair: PairResult, is_loop: bool) -> None:
        """Add an accepted pass (i, j) to the graph."""
        with self.timer.stage("graph"):
            self.graph.add_pass(i, j, pair, functools.partial(_shared_intrinsics, pair), is_loop=is_loop)
        if is_loop:
            self.loops_accepted += 1
            self.loop_views.update((i, j))
            log.debug("accept loop edge (%d, %d): pose conf %.3f", i, j, pair.conf_ij)
        else:
            log.debug("accept pass (%d, %d): pose conf %.3f", i, j, pair.conf_ij)

    def outcomes(self) -> list[tuple[int, int, float]]:
        """(i, j, weight) of every pass that passed the confidence test: 0 when a consistency check left it
        out, else the outlier weight the last PGO covering it gave (1 = full weight, also when robust is off).
        """
        weights = self.graph.backend.outlier_weights() if self.graph.backend is not None else None
        kept = [(i, j, 1.0 if weights is None else float(weights[edge])) for i, j, edge in self.graph.pass_edges]
        return kept + [(i, j, 0.0) for i, j in self.left_out]

    def robust_summary(self, reject_weight: float) -> dict[str, int | bool]:
        """What the robust graph did: passes left out by the checks, down-weighted (and rejected) by PGO."""
        left_loops = sum(i - j > self.config.neighbor_edge_num for i, j in self.left_out)
        weights = np.array([w for _, _, w in self.outcomes()[: len(self.graph.pass_edges)]])
        return {
            "enabled": self.config.robust,
            "inconsistent_neighbour_passes": len(self.left_out) - left_loops,
            "inconsistent_loops": left_loops,
            "pgo_downweighted_passes": int(np.sum(weights < 1.0)),
            "pgo_rejected_passes": int(np.sum(weights < reject_weight)),
        }


def _make_loop_gate(config: SlamConfig) -> Any:
    if not config.robust:
        return None
    from vista_edge.loops.consistency import LoopGate, Thresholds

    return LoopGate(Thresholds(), window=LOOP_CONFIRM_VIEWS)
