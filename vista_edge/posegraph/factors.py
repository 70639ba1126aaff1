"""Sim(3) between-factors of the ViSTA pose graph: residuals and their analytic Jacobians.

Edge (a, b, E): r = Log(E · N_a⁻¹ · N_b) (OFFICIAL_FACTS §4), zero when N_a = N_b · E, with nodes
N = world_T_cam. Nodes are perturbed on the left, N ← Exp(δ)·N (as the official optimiser), so

    ∂r/∂δ_b = Jr⁻¹(r) · Ad(N_b⁻¹),   ∂r/∂δ_a = -∂r/∂δ_b,

(E N_a⁻¹ Exp(δ) N_b = X · Exp(Ad(N_b⁻¹) δ) with X = E N_a⁻¹ N_b) — one 7x7 block per edge.
The factors know nothing of solvers (GTSAM `BetweenFactor`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import IntEnum

import numpy as np

from vista_edge.geometry import sim3


class EdgeKind(IntEnum):
    """Who made an edge, which decides whether outlier weighting may touch it (`outliers`)."""

    TRUSTED = 0  # scale edges (depth ratios) and odometry (VO): never down-weighted
    NEIGHBOUR = 1  # a pass between nearby keyframes
    LOOP = 2  # a loop-closure pass


@dataclass(frozen=True)
class EdgeSet:
    """All edges as arrays: endpoints (E,), measurements (E, 4, 4), weights (E, 7), loop flags (E,).

    `kind` (E,) int8 `EdgeKind` (None: loop edges LOOP, others NEIGHBOUR). `information` (E, 7, 7)
    is present only when some edge has a full information matrix; the others then hold diag(weight).
    """

    a: np.ndarray
    b: np.ndarray
    measurement: np.ndarray
    weight: np.ndarray
    loop: np.ndarray
    kind: np.ndarray | None = None
    information: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.a)

    @property
    def kinds(self) -> np.ndarray:
        """`kind`, or the one implied by the loop flags."""
        if self.kind is not None:
            return self.kind
        return np.where(self.loop, EdgeKind.LOOP, EdgeKind.NEIGHBOUR).astype(np.int8)

    def subset(self, keep: np.ndarray) -> EdgeSet:
        """The edges selected by a boolean mask or index array."""
        return EdgeSet(
            self.a[keep],
            self.b[keep],
            self.measurement[keep],
            self.weight[keep],
            self.loop[keep],
            None if self.kind is None else self.kind[keep],
            None if self.information is None else self.information[keep],
        )

    def scaled(self, factor: np.ndarray) -> EdgeSet:
        """The same edges with every weight (and information matrix) multiplied by `factor` (E,)."""
        information = None if self.information is None else factor[:, None, None] * self.information
        return replace(self, weight=factor[:, None] * self.weight, information=information)


def edge_errors(world_T_nodes: np.ndarray, edges: EdgeSet, nodes_T_world: np.ndarray | None = None) -> np.ndarray:
    """E · N_a⁻¹ · N_b (E, 4, 4), identity for a satisfied edge; `nodes_T_world` = the node inverses if known."""
    if nodes_T_world is None:
        return edges.measurement @ sim3.inverse(world_T_nodes[edges.a]) @ world_T_nodes[edges.b]
    return edges.measurement @ nodes_T_world[edges.a] @ world_T_nodes[edges.b]


def residuals(world_T_nodes: np.ndarray, edges: EdgeSet, nodes_T_world: np.ndarray | None = None) -> np.ndarray:
    """r = Log(E · N_a⁻¹ · N_b), (E, 7) in tangent order (rho, phi, sigma)."""
    return sim3.log(edge_errors(world_T_nodes, edges, nodes_T_world))


def jacobians_b(r: np.ndarray, b_T_world: np.ndarray) -> np.ndarray:
    """∂r/∂δ_b = Jr⁻¹(r)·Ad(N_b⁻¹) (E, 7, 7) from the residuals and the inverses of the b nodes."""
    return sim3.right_jacobian_inverse(r) @ sim3.adjoint(b_T_world)


def gradients_b(r: np.ndarray, weighted_r: np.ndarray, b_T_world: np.ndarray) -> np.ndarray:
    """(∂r/∂δ_b)ᵀ·(w∘r) (E, 7) without forming the Jacobians (the gradient of a chord step)."""
    return sim3.adjoint_transpose_apply(b_T_world, sim3.right_jacobian_inverse_transpose_apply(r, weighted_r))


def residuals_and_jacobians(world_T_nodes: np.ndarray, edges: EdgeSet) -> tuple[np.ndarray, np.ndarray]:
    """(r (E, 7), ∂r/∂δ_b (E, 7, 7)); ∂r/∂δ_a is its negative."""
    r = residuals(world_T_nodes, edges)
    return r, jacobians_b(r, sim3.inverse(world_T_nodes[edges.b]))


def squared_norms(r: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """s_e = Σᵢ wᵢ rᵢ² per edge, the official cost of an edge."""
    return np.einsum("ei,ei->e", weight * r, r)


def weighted(r: np.ndarray, weight: np.ndarray, information: np.ndarray | None) -> np.ndarray:
    """Ω·r per edge (E, 7): w∘r for diagonal weights, the full information matrix when given."""
    if information is None:
        return weight * r
    return np.einsum("eij,ej->ei", information, r)


def edge_costs(r: np.ndarray, edges: EdgeSet) -> np.ndarray:
    """rᵀΩr per edge (E,): `squared_norms` unless some edge has a full information matrix."""
    if edges.information is None:
        return squared_norms(r, edges.weight)
    return np.einsum("ei,ei->e", weighted(r, edges.weight, edges.information), r)
