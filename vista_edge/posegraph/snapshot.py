"""Frozen copies of a pose graph for optimisation off the tracking thread, and their results.

`PoseGraph.snapshot()` copies the arrays under the graph's lock; `optimize_snapshot` touches only
that copy (so it can run in a worker while nodes and edges keep being added), and
`PoseGraph.apply(result)` merges the optimised poses back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.posegraph import factors
from vista_edge.posegraph.lm import LMParams, OptimizeReport, levenberg_marquardt


@dataclass(frozen=True)
class GraphSnapshot:
    """Nodes (N, 4, 4) world_T_cam, their views (N,), all edges, and the free mask after gauge fixing (N,)."""

    world_T_nodes: np.ndarray
    views: np.ndarray
    edges: factors.EdgeSet
    free: np.ndarray

    @property
    def num_nodes(self) -> int:
        return len(self.world_T_nodes)


@dataclass(frozen=True)
class OptimizationResult:
    """Optimised poses of the snapshot's free nodes (ids (F,), poses (F, 4, 4)) and the report."""

    num_nodes: int
    free_ids: np.ndarray
    world_T_free_before: np.ndarray
    world_T_free: np.ndarray
    report: OptimizeReport


def optimize_snapshot(snapshot: GraphSnapshot, params: LMParams) -> OptimizationResult:
    """LM on the edges with at least one free endpoint; fixed nodes stay as they are."""
    edges = snapshot.edges
    active = snapshot.free[edges.a] | snapshot.free[edges.b]
    poses, report = levenberg_marquardt(snapshot.world_T_nodes, snapshot.free, edges.subset(active), params)
    free_ids = np.flatnonzero(snapshot.free)
    return OptimizationResult(
        snapshot.num_nodes, free_ids, snapshot.world_T_nodes[free_ids].copy(), poses[free_ids], report
    )
