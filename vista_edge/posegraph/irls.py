"""Iteratively reweighted LM: plain least squares first, then weights from the residuals, re-solved.

Round 0 is the plain weighted least-squares optimum (what `robust: off` gives). Its residuals give
each neighbour and loop pass a weight (`outliers.robust_weights`: a scale estimated from the data,
a threshold); LM re-solves with the passes' weights scaled, warm-started, and the weights are
re-estimated at the new optimum. The threshold is graduated (as GNC): it starts at the worst pass's
cost / `anneal` and falls by `anneal` per round to the χ² τ²; there, it stops once no weight moves
by more than `weight_tol`, or after `SETTLED_ROUNDS` solves. On a clean graph no pass exceeds τ²
and the first reweighting changes nothing: the result is the plain optimum, for one residual
evaluation more. Each LM run is monotone on its own cost; the weights are those of an M-estimator
with the flat-core Cauchy cost of `outliers`.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from vista_edge.posegraph import factors
from vista_edge.posegraph.factors import EdgeKind
from vista_edge.posegraph.lm import LMParams, OptimizeReport, levenberg_marquardt
from vista_edge.posegraph.outliers import normalized_costs, resolution_floor, robust_weights
from vista_edge.posegraph.rows import map_rows

#: Solves at the final threshold τ² (the weights of its first solve, then re-estimated once).
SETTLED_ROUNDS = 2


def reweighted_levenberg_marquardt(
    world_T_nodes: np.ndarray, free: np.ndarray, edges: factors.EdgeSet, params: LMParams
) -> tuple[np.ndarray, OptimizeReport, np.ndarray]:
    """(poses, report, final weight per edge (E,)); `params.outliers` must be set."""
    model = params.outliers
    plain = replace(params, outliers=None)
    poses, first = levenberg_marquardt(world_T_nodes, free, edges, plain)
    weights = np.ones(len(edges))
    if first.num_free_nodes == 0 or len(edges) == 0:
        return poses, first, weights
    kinds = edges.kinds
    scored = kinds != EdgeKind.TRUSTED
    if not scored.any():  # only trusted edges: nothing to weigh
        return poses, first, weights
    floor = resolution_floor(edges.measurement[scored], edges.weight[scored])
    totals = {"iterations": first.iterations, "rejected_steps": first.rejected_steps}
    totals["factorizations"], totals["time_s"] = first.factorizations, first.time_s
    last, rounds, threshold, solved_at_threshold = first, 0, np.inf, 0
    for _ in range(model.max_rounds):
        r = map_rows(functools.partial(_residuals, poses, edges), len(edges))
        costs = normalized_costs(r, edges.weight, kinds, model.min_class_edges, floor)
        # graduated: the first threshold cuts only the passes within `anneal`x of the worst, then it
        # falls by `anneal` per round down to τ² (a least-squares solution bent by a wrong pass
        # shows large residuals on the right passes around it too; they must not be cut with it)
        start = float(np.max(costs)) / model.anneal
        threshold = max(model.threshold, min(threshold / model.anneal, start))
        new_weights = robust_weights(costs, kinds, model, threshold)
        settled = threshold <= model.threshold
        if settled and float(np.max(np.abs(new_weights - weights))) <= model.weight_tol:
            break
        if settled and solved_at_threshold >= SETTLED_ROUNDS:
            break  # passes on the threshold's edge still trade weight: the map no longer moves for them
        solved_at_threshold += int(settled)
        weights = new_weights
        rounds += 1
        # every round is solved to tolerance: from a start that a wrong pass misplaced, a few
        # iterations per round stop in the twisted minimum, where the right passes look wrong
        poses, last = levenberg_marquardt(poses, free, edges.scaled(weights), plain)
        for name in totals:
            totals[name] += getattr(last, name)
    report = replace(
        last,
        cost_before=first.cost_before,
        robust_rounds=rounds,
        downweighted=int(np.sum(weights < 1.0)),
        rejected=int(np.sum(weights < model.reject_weight)),
        **totals,
    )
    return poses, report, weights


def _residuals(world_T_nodes: np.ndarray, edges: factors.EdgeSet, rows: slice) -> np.ndarray:
    return factors.residuals(world_T_nodes, edges.subset(rows))
