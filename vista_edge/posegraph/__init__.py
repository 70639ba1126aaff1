"""Sim(3) pose-graph backend: sparse Levenberg–Marquardt over the ViSTA node/edge graph.

g = PoseGraph(); n = g.add_node(view, world_T_cam); g.add_pose_edge(a, b, b_T_a, conf)
g.add_scale_edge(a, b, s, conf); report = g.optimize(free=None); g.pose(n)
"""

from vista_edge.posegraph.async_optimizer import AsyncOptimizer
from vista_edge.posegraph.graph import PoseGraph
from vista_edge.posegraph.lm import LMParams, OptimizeReport, StopReason
from vista_edge.posegraph.robust import KernelKind, RobustKernel
from vista_edge.posegraph.snapshot import GraphSnapshot, OptimizationResult, optimize_snapshot

__all__ = [
    "AsyncOptimizer",
    "GraphSnapshot",
    "KernelKind",
    "LMParams",
    "OptimizationResult",
    "OptimizeReport",
    "PoseGraph",
    "RobustKernel",
    "StopReason",
    "optimize_snapshot",
]
