"""The ViSTA Sim(3) pose graph: nodes (one per view per accepted pass), pose edges and scale edges.

Conventions (OFFICIAL_FACTS §4): a node is N = world_T_cam = [[sR, t], [0, 1]]; edge (a, b, E) has
residual Log(E · N_a⁻¹ · N_b) and is satisfied exactly when N_a = N_b · E; cost = Σ wᵀ r² (rᵀΩr for
relative edges with a full information matrix, `add_relative_edge`).
Thread-safe: every method takes the graph's lock, and `snapshot` / `apply` let the optimiser run
in another thread (see `AsyncOptimizer`). Nodes and edges are stored in NumPy arrays that grow by
doubling (`_Column`), so snapshots are slices, not list conversions. Optimisation itself is the pure
function `optimize(factor_graph, initial, params) -> LMResult`; `PoseGraph.optimize` is it plus
writing the values back.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from vista_edge.errors import ConfigError, GraphError
from vista_edge.geometry import sim3
from vista_edge.posegraph import factors, gauge, validation
from vista_edge.posegraph.lm import LMParams, OptimizeReport
from vista_edge.posegraph.snapshot import GraphSnapshot, OptimizationResult, optimize_snapshot

#: Weight of the 6 pose components of a scale edge (official `id_pose_conf`).
SCALE_EDGE_POSE_WEIGHT = 2.0


class _Column:
    """An append-only array of rows of one shape and dtype, grown by doubling (amortised O(1) append)."""

    def __init__(self, row_shape: tuple[int, ...], dtype: type) -> None:
        self._data = np.zeros((16, *row_shape), dtype=dtype)
        self._size = 0

    def append(self, row) -> None:
        if self._size == len(self._data):
            self._data = np.concatenate([self._data, np.zeros_like(self._data)])
        self._data[self._size] = row
        self._size += 1

    def __len__(self) -> int:
        return self._size

    @property
    def view(self) -> np.ndarray:
        """The filled rows (a view: copy before handing out)."""
        return self._data[: self._size]


class PoseGraph:
    """Build with add_node / add_pose_edge / add_scale_edge, then optimize(); read back with pose(n)."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._poses = _Column((4, 4), np.float64)
        self._views = _Column((), np.int64)
        self._edge_a = _Column((), np.int64)
        self._edge_b = _Column((), np.int64)
        self._measurements = _Column((4, 4), np.float64)
        self._weights = _Column((7,), np.float64)
        self._loop = _Column((), bool)
        self._kind = _Column((), np.int8)
        self._outlier_weight = _Column((), np.float64)  # of the last optimisation that covered the edge
        self._information: dict[int, np.ndarray] = {}  # edges with a full 7x7 information matrix

    # ---- building -------------------------------------------------------------------------------
    def add_node(self, view: int, world_T_cam: np.ndarray) -> int:
        """Add a node of `view` with initial pose world_T_cam (4x4 similarity); returns its id."""
        pose = validation.similarity("pose", world_T_cam)
        view = validation.view_id(view)
        with self._lock:
            self._poses.append(pose)
            self._views.append(view)
            return len(self._poses) - 1

    def add_pose_edge(self, a: int, b: int, b_T_a: np.ndarray, conf: float, loop: bool = False) -> int:
        """Pose edge of one pass: satisfied when pose(a) == pose(b) @ b_T_a (b_T_a: 4x4 SE(3)).

        For the official pass (i, j) with relative pose T_ij (camera i in camera j) this is
        add_pose_edge(node_i, node_j, T_ij, conf). Weight = conf on all 7 residual components.
        `loop=True` marks a loop-closure edge (the only ones a fixed `RobustKernel` acts on); the
        data-driven outlier weighting (`LMParams.outliers`) acts on every pose edge.
        """
        with self._lock:
            a = validation.node_id("a", a, len(self._poses))
            b = validation.node_id("b", b, len(self._poses))
            kind = factors.EdgeKind.LOOP if loop else factors.EdgeKind.NEIGHBOUR
            measurement = validation.rigid("b_T_a", b_T_a)
            return self._add_edge(a, b, measurement, validation.positive("conf", conf), None, loop, kind)

    def add_relative_edge(
        self,
        a: int,
        b: int,
        b_T_a: np.ndarray,
        information: np.ndarray,
        scale_information: float | None = None,
        *,
        trusted: bool = True,
    ) -> int:
        """Relative Sim(3) edge with a full information matrix: satisfied when pose(a) == pose(b) @ b_T_a.

        For odometry (visual odometry between keyframes). `b_T_a` is a 4x4 similarity whose
        translation is in node b's units. `information` is 7x7 in the residual's tangent order
        (rho: translation, phi: rotation, sigma: log scale), or 6x6 (rho, phi) with
        `scale_information` for sigma; cost rᵀΩr with r = Log(b_T_a · N_a⁻¹ · N_b). `trusted`
        edges (the default) are never down-weighted by the outlier weighting; `trusted=False`
        lets it weigh the edge like a neighbour pass.
        """
        with self._lock:
            a = validation.node_id("a", a, len(self._poses))
            b = validation.node_id("b", b, len(self._poses))
            measurement = validation.similarity("b_T_a", b_T_a)
            omega = validation.information(information, scale_information)
            kind = factors.EdgeKind.TRUSTED if trusted else factors.EdgeKind.NEIGHBOUR
            edge = self._add_edge(a, b, measurement, 1.0, None, False, kind)
            self._weights.view[edge] = np.diag(omega)
            self._information[edge] = omega
            return edge

    def add_scale_edge(self, a: int, b: int, scale: float, conf: float) -> int:
        """Scale edge: satisfied when pose(a) == pose(b) @ Sim3(I, 0, scale).

        Official use: a later node n of a view to the view's first node f, add_scale_edge(n, f, s, c),
        so N_n = N_f · Sim3(s). Weight = [2]*6 + [conf].
        """
        with self._lock:
            a = validation.node_id("a", a, len(self._poses))
            b = validation.node_id("b", b, len(self._poses))
            s = validation.positive("scale", scale)
            measurement = sim3.from_scale(s)
            scale_conf = validation.positive("conf", conf)
            return self._add_edge(
                a, b, measurement, SCALE_EDGE_POSE_WEIGHT, scale_conf, False, factors.EdgeKind.TRUSTED
            )

    def _add_edge(
        self,
        a: int,
        b: int,
        measurement: np.ndarray,
        pose_weight: float,
        scale_weight: float | None,
        loop: bool,
        kind: factors.EdgeKind,
    ) -> int:
        if a == b:
            raise GraphError(f"edge from node {a} to itself: an edge needs two different nodes")
        weight = np.full(7, pose_weight)
        if scale_weight is not None:
            weight[6] = scale_weight
        self._edge_a.append(a)
        self._edge_b.append(b)
        self._measurements.append(measurement)
        self._weights.append(weight)
        self._loop.append(bool(loop))
        self._kind.append(int(kind))
        self._outlier_weight.append(1.0)
        return len(self._edge_a) - 1

    # ---- reading --------------------------------------------------------------------------------
    @property
    def num_nodes(self) -> int:
        return len(self._poses)

    @property
    def num_edges(self) -> int:
        return len(self._edge_a)

    def __len__(self) -> int:
        return self.num_nodes

    def pose(self, node: int) -> np.ndarray:
        """world_T_cam of a node (4x4 similarity, a copy)."""
        with self._lock:
            return self._poses.view[validation.node_id("node", node, len(self._poses))].copy()

    def poses(self) -> np.ndarray:
        """All node poses (N, 4, 4)."""
        with self._lock:
            return self._poses.view.copy()

    def view(self, node: int) -> int:
        with self._lock:
            return int(self._views.view[validation.node_id("node", node, len(self._poses))])

    def window(self, first_view: int, extra_views: Iterable[int] = ()) -> list[int]:
        """Free set of the official windowed PGO: nodes of views ≥ first_view plus nodes of loop-related views.

        The pipeline passes first_view = max(0, num_views - 2·pgo_every).
        """
        with self._lock:
            return gauge.window(self._views.view, first_view, extra_views).tolist()

    def edges(self) -> factors.EdgeSet:
        """All edges as arrays (copies)."""
        with self._lock:
            information = None
            if self._information:
                weights = self._weights.view
                information = np.zeros((len(weights), 7, 7))
                information[:, np.arange(7), np.arange(7)] = weights
                ids = np.fromiter(self._information, dtype=np.int64, count=len(self._information))
                information[ids] = np.stack(list(self._information.values()))
            return factors.EdgeSet(
                self._edge_a.view.copy(),
                self._edge_b.view.copy(),
                self._measurements.view.copy(),
                self._weights.view.copy(),
                self._loop.view.copy(),
                self._kind.view.copy(),
                information,
            )

    def outlier_weights(self) -> np.ndarray:
        """Per edge (E,): the outlier weight the last optimisation covering it gave (1 = full, or never weighed)."""
        with self._lock:
            return self._outlier_weight.view.copy()

    def cost(self) -> float:
        """Σ wᵀ r² over all edges at the current poses (no robust kernel)."""
        edges = self.edges()
        if len(edges) == 0:
            return 0.0
        return float(np.sum(factors.edge_costs(factors.residuals(self.poses(), edges), edges)))

    # ---- optimisation ---------------------------------------------------------------------------
    def snapshot(self, free: Iterable[int] | None = None) -> GraphSnapshot:
        """Frozen copy for optimisation; free = node ids to optimise (None = all), gauges fixed."""
        with self._lock:
            edges = self.edges()
            mask = gauge.free_mask(self.num_nodes, free)
            mask = gauge.fix_gauges(mask, edges.a, edges.b)
            return GraphSnapshot(self.poses(), self._views.view.copy(), edges, mask)

    def apply(self, result: OptimizationResult) -> None:
        """Merge an optimisation result back.

        Optimised nodes take their new poses. Nodes added since the snapshot move rigidly with the
        optimised node they hang from: each gets the world correction N_new·N_old⁻¹ of the first
        already-corrected neighbour found by sweeping the edges in insertion order.
        """
        with self._lock:
            n_old = result.num_nodes
            correction = np.broadcast_to(np.eye(4), (self.num_nodes, 4, 4)).copy()
            correction[result.free_ids] = result.world_T_free @ sim3.inverse(result.world_T_free_before)
            self._poses.view[result.free_ids] = result.world_T_free  # the merge swaps values
            if result.edge_weights is not None:
                covered = np.flatnonzero(np.isfinite(result.edge_weights))
                self._outlier_weight.view[covered] = result.edge_weights[covered]
            if self.num_nodes > n_old:
                self._carry_new_nodes(n_old, correction)

    def _carry_new_nodes(self, n_old: int, correction: np.ndarray) -> None:
        assigned = np.arange(self.num_nodes) < n_old
        a, b = self._edge_a.view, self._edge_b.view
        changed = True
        while changed:
            changed = False
            for src, dst in ((a, b), (b, a)):
                hits = np.flatnonzero(assigned[src] & ~assigned[dst])
                if len(hits):
                    dst_ids, first = np.unique(dst[hits], return_index=True)
                    correction[dst_ids] = correction[src[hits[first]]]
                    assigned[dst_ids] = True
                    changed = True
        poses = self._poses.view
        poses[n_old:] = correction[n_old:] @ poses[n_old:]

    def optimize(
        self, free: Iterable[int] | None = None, params: LMParams | None = None, **overrides
    ) -> OptimizeReport:
        """Optimise in place (synchronous). `overrides` replace LMParams fields, e.g. max_iters=20."""
        params = params or LMParams()
        if overrides:
            unknown = set(overrides) - set(LMParams.__dataclass_fields__)
            if unknown:
                raise ConfigError(f"unknown optimize option(s) {sorted(unknown)}: use fields of LMParams")
            params = replace(params, **overrides)
        result = optimize_snapshot(self.snapshot(free), params)
        self.apply(result)
        return result.report
