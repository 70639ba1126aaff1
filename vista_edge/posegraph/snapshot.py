"""The pure optimisation function, frozen copies of a pose graph, and their results.

GTSAM-style (`LevenbergMarquardtOptimizer(graph, initial, params).optimize()`):

    result = optimize(factor_graph, initial, params)   # pure: new values, nothing mutated
    result.values, result.iterations, result.cost, result.stop_reason

`PoseGraph.snapshot()` copies the arrays under the graph's lock; `optimize_snapshot` touches only
that copy (so it can run in a worker while nodes and edges keep being added), and
`PoseGraph.apply(result)` merges the optimised poses back by swapping in the new values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.errors import GraphError
from vista_edge.posegraph import factors
from vista_edge.posegraph.irls import reweighted_levenberg_marquardt
from vista_edge.posegraph.lm import LMParams, OptimizeReport, StopReason, levenberg_marquardt


@dataclass(frozen=True)
class FactorGraph:
    """What is optimised, without values: all edges and which nodes are free (N,), gauges already fixed."""

    edges: factors.EdgeSet
    free: np.ndarray

    @property
    def num_nodes(self) -> int:
        return len(self.free)


@dataclass(frozen=True)
class LMResult:
    """`values` (N, 4, 4): world_T_cam of every node after optimisation (fixed nodes as given)."""

    values: np.ndarray
    report: OptimizeReport
    # outlier weight of every edge of the graph (1 = full weight; NaN: outside the free set, not optimised)
    edge_weights: np.ndarray | None = None

    @property
    def iterations(self) -> int:
        return self.report.iterations

    @property
    def cost(self) -> float:
        return self.report.cost_after

    @property
    def stop_reason(self) -> StopReason:
        return self.report.stop_reason


def optimize(graph: FactorGraph, initial: np.ndarray, params: LMParams | None = None) -> LMResult:
    """LM on the edges with at least one free endpoint, from `initial` (N, 4, 4); pure (copies in, new values out)."""
    initial = np.asarray(initial, dtype=float)
    if initial.shape != (graph.num_nodes, 4, 4):
        raise GraphError(f"initial has shape {initial.shape}: pass ({graph.num_nodes}, 4, 4) node poses")
    edges = graph.edges
    params = params or LMParams()
    active = graph.free[edges.a] | graph.free[edges.b]
    if params.outliers is None:
        values, report = levenberg_marquardt(initial, graph.free, edges.subset(active), params)
        return LMResult(values, report)
    values, report, active_weights = reweighted_levenberg_marquardt(initial, graph.free, edges.subset(active), params)
    weights = np.full(len(edges), np.nan)
    weights[active] = active_weights
    return LMResult(values, report, weights)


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

    @property
    def factor_graph(self) -> FactorGraph:
        return FactorGraph(self.edges, self.free)


@dataclass(frozen=True)
class OptimizationResult:
    """Optimised poses of the snapshot's free nodes (ids (F,), poses (F, 4, 4)) and the report."""

    num_nodes: int
    free_ids: np.ndarray
    world_T_free_before: np.ndarray
    world_T_free: np.ndarray
    report: OptimizeReport
    edge_weights: np.ndarray | None = None  # outlier weights of the snapshot's edges (None: no weighting ran)


def optimize_snapshot(snapshot: GraphSnapshot, params: LMParams) -> OptimizationResult:
    """`optimize` on a snapshot, as the optimised free nodes' poses before and after (for `PoseGraph.apply`)."""
    result = optimize(snapshot.factor_graph, snapshot.world_T_nodes, params)
    free_ids = np.flatnonzero(snapshot.free)
    return OptimizationResult(
        snapshot.num_nodes,
        free_ids,
        snapshot.world_T_nodes[free_ids].copy(),
        result.values[free_ids],
        result.report,
        result.edge_weights,
    )
