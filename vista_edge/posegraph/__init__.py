"""Sim(3) pose-graph backend: sparse Levenberg–Marquardt over the ViSTA node/edge graph.

g = PoseGraph(); n = g.add_node(view, world_T_cam); g.add_pose_edge(a, b, b_T_a, conf)
g.add_scale_edge(a, b, s, conf); g.add_relative_edge(a, b, b_T_a, information_7x7)
report = g.optimize(free=None, outliers=OutlierModel()); g.pose(n); g.outlier_weights()

Pure, GTSAM-style: result = optimize(g.snapshot().factor_graph, initial, params); result.values
"""

from vista_edge.posegraph.async_optimizer import AsyncOptimizer
from vista_edge.posegraph.factors import EdgeKind
from vista_edge.posegraph.graph import PoseGraph
from vista_edge.posegraph.lm import LMParams, OptimizeReport, StopReason
from vista_edge.posegraph.outliers import OutlierModel
from vista_edge.posegraph.robust import KernelKind, RobustKernel
from vista_edge.posegraph.snapshot import (
    FactorGraph,
    GraphSnapshot,
    LMResult,
    OptimizationResult,
    optimize,
    optimize_snapshot,
)

__all__ = [
    "AsyncOptimizer",
    "EdgeKind",
    "FactorGraph",
    "GraphSnapshot",
    "KernelKind",
    "LMParams",
    "LMResult",
    "OptimizationResult",
    "OptimizeReport",
    "OutlierModel",
    "PoseGraph",
    "RobustKernel",
    "StopReason",
    "optimize",
    "optimize_snapshot",
]
