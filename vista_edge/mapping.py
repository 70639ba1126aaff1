"""Pose-graph construction as the official `connect_view_i_j` (OFFICIAL_FACTS §4, §5).

A *view* is a keyframe; a *node* is one view as seen by one accepted two-view pass. Each
accepted pass (i, j) adds a node for i then one for j, a pose edge between them with the
pass's relative pose, and a scale edge from every later node of a view to that view's
first node. Nodes start where the official code starts them, so `pgo: false` (no
optimisation) reproduces the paper's chained-relative-poses ablation.

Poses are 4x4 Sim(3) matrices `world_T_node = [[s R, t], [0, 1]]`. Only two depth maps are
kept per view (its first node's, for scale edges, and its best node's, for the outputs),
not one per node: a 400-keyframe run would otherwise hold > 1 GB.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vista_edge.frontend import PairResult
from vista_edge.geometry import sim3
from vista_edge.spill import Spilled, resolve

MIN_WEIGHT = 1e-6


class PassIntrinsics:
    """The shared K of one accepted pass, estimated on first use (it is the costliest step here).

    A node that becomes its view's best is often superseded by a later pass within a few
    keyframes; its K is then never estimated. Until then the estimator holds the pass's
    pointmaps (so they must not be modified); once estimated, it is dropped.
    """

    __slots__ = ("_K", "_estimate")

    def __init__(self, estimate: Callable[[], np.ndarray]) -> None:
        self._estimate: Callable[[], np.ndarray] | None = estimate
        self._K: np.ndarray | None = None

    def __call__(self) -> np.ndarray:
        if self._estimate is not None:
            self._K = np.asarray(self._estimate(), dtype=np.float64)
            self._estimate = None
        return self._K


@dataclass(frozen=True)
class NodeMaps:
    """Depth (z of the pass's pointmap, network units), confidence, and the pass's shared K.

    Only a view's best node carries its pass's `intrinsics`, the only K ever read (outputs).
    """

    depth: np.ndarray
    conf: np.ndarray
    mean_conf: float
    intrinsics: PassIntrinsics | None = None

    @property
    def K(self) -> np.ndarray | None:
        return None if self.intrinsics is None else self.intrinsics()


@dataclass
class ViewRecord:
    """What the graph keeps per view: its node ids, first and best node, their maps.

    A retired view's maps are `Spilled` (on disk, `vista_edge.spill`): read them with
    `first_maps()` / `best_maps()`; `best_mean_conf` stays in memory for the best-node test.
    """

    nodes: list[int] = field(default_factory=list)
    partners: list[int] = field(default_factory=list)
    first: NodeMaps | Spilled | None = None
    best_node: int = -1
    best: NodeMaps | Spilled | None = None
    best_mean_conf: float = -np.inf

    def first_maps(self) -> NodeMaps | None:
        return resolve(self.first)

    def best_maps(self) -> NodeMaps | None:
        return resolve(self.best)


def split_sim3(world_T_node: np.ndarray) -> tuple[np.ndarray, float]:
    """`sim3.split` with the scale as a Python float: a weak scalar, so float32 maps scaled by it stay float32."""
    pose, scale = sim3.split(world_T_node)
    return pose, float(scale)


def depth_scale(
    depth_n: np.ndarray,
    conf_n: np.ndarray,
    depth_f: np.ndarray,
    conf_f: np.ndarray,
    scratch: np.ndarray | None = None,
) -> tuple[float, float]:
    """Scale s with s·D_n ≈ D_f and its confidence (official estimate_scale_with_depth_and_confidence).

    s = Σ w D_n D_f / Σ w D_n², w = max(c_n c_f, 1e-6); confidence = mean(sqrt(c_n c_f)).
    It runs for every node but a view's first, so the temporaries go to `scratch` (2, H, W)
    when given (fresh 224x224 buffers cost page faults), every sum, the mean too, is a float32
    BLAS dot product, and the floor is applied only where it changes a weight (network
    confidences are >= 1: a read-only minimum is cheaper than rewriting every weight).
    """
    if scratch is None:
        scratch = np.empty((2, *conf_n.shape), dtype=np.result_type(conf_n, conf_f, depth_n))
    weights, root = scratch[0], scratch[1]
    np.multiply(conf_n, conf_f, out=weights)
    np.sqrt(weights, out=root)
    confidence = float(np.vdot(root.ravel(), _ones(root.size, root.dtype))) / root.size
    floor = weights.dtype.type(MIN_WEIGHT)
    if weights.min() < floor:
        np.maximum(weights, floor, out=weights)
    weighted_n = np.multiply(weights, depth_n, out=weights).ravel()
    scale = float(np.vdot(weighted_n, depth_f.ravel())) / float(np.vdot(weighted_n, depth_n.ravel()))
    return scale, confidence


@functools.cache
def _ones(size: int, dtype: np.dtype) -> np.ndarray:
    """A read-only vector of ones, so a mean is one BLAS dot product."""
    ones = np.ones(size, dtype=dtype)
    ones.flags.writeable = False
    return ones


class ViewGraph:
    """Nodes, edges and initial poses of the pose graph, plus the backend that optimises them.

    `backend` is a `vista_edge.posegraph.PoseGraph` (or None for `pgo: false`): the graph
    mirrors every node and edge into it and reads the optimised poses back.
    """

    def __init__(self, backend: object | None = None, *, intrinsics_window: int = 4) -> None:
        self.backend = backend
        # best-node K stays unestimated while a view is among the last `intrinsics_window` ones
        # (its pass's pointmaps are held meanwhile: a few MB), then it is estimated and they are freed
        self.intrinsics_window = intrinsics_window
        self._unsettled_views: set[int] = set()
        self._buffers: np.ndarray | None = None
        self.views: list[ViewRecord] = []
        self.node_views: list[int] = []
        self.node_poses: list[np.ndarray] = []
        self.edge_count = 0
        self._backend_ids: list[int] = []
        self._pending_edges: list[tuple[str, int, int, object, float]] = []
        self.pass_edges: list[tuple[int, int, int]] = []  # (view i, view j, backend edge id) per pass

    @property
    def view_count(self) -> int:
        return len(self.views)

    def add_view(self) -> int:
        """Register a new keyframe; it gets nodes only through accepted passes."""
        self.views.append(ViewRecord())
        view = len(self.views) - 1
        settled = [v for v in self._unsettled_views if v < view - self.intrinsics_window]
        for old_view in settled:
            self.views[old_view].best_maps().intrinsics()
            self._unsettled_views.discard(old_view)
        return view

    def add_pass(
        self, i: int, j: int, pair: PairResult, intrinsics: Callable[[], np.ndarray], *, is_loop: bool = False
    ) -> None:
        """Add the nodes and edges of an accepted pass (i, j), i > j (official connect_view_i_j).

        `intrinsics()` estimates the pass's shared K; it is called at most once, and only if
        one of the two new nodes is still its view's best node a few keyframes later.
        """
        shared_K = PassIntrinsics(intrinsics)
        view_i_is_new = not self.views[i].nodes
        node_i = self._add_node(i, j, pair.pts3d_i[..., 2], pair.conf_i, shared_K)
        node_j = self._add_node(j, i, pair.pts3d_j[..., 2], pair.conf_j, shared_K)
        pose_ij = pair.pose_ij.astype(np.float64)
        if view_i_is_new:
            self.node_poses[node_i] = self.node_poses[node_j] @ pose_ij
        self._pending_edges.append(("loop" if is_loop else "pose", node_i, node_j, pose_ij, float(pair.conf_ij)))
        self._flush_to_backend()

    def _flush_to_backend(self) -> None:
        """Mirror the pass's nodes (with their final initial poses) and edges into the backend.

        Initial poses are products of chained float32 passes: each is snapped back onto the
        nearest similarity first, so rounding cannot build up over a long flight.
        """
        if self.backend is not None:
            for node in range(len(self._backend_ids), len(self.node_poses)):
                self.node_poses[node] = sim3.nearest(self.node_poses[node])
                self._backend_ids.append(self.backend.add_node(self.node_views[node], self.node_poses[node]))
            for kind, a_local, b_local, measurement, conf in self._pending_edges:
                a, b = self._backend_ids[a_local], self._backend_ids[b_local]
                if kind == "scale":
                    self.backend.add_scale_edge(a, b, measurement, conf)
                else:
                    edge = self.backend.add_pose_edge(a, b, measurement, conf, loop=kind == "loop")
                    self.pass_edges.append((self.node_views[a_local], self.node_views[b_local], edge))
        self.edge_count += len(self._pending_edges)
        self._pending_edges.clear()

    def add_relative_edge(
        self,
        view_a: int,
        view_b: int,
        b_T_a: np.ndarray,
        information: np.ndarray,
        scale_information: float | None = None,
        *,
        trusted: bool = True,
    ) -> int | None:
        """Odometry between two views' first nodes (`PoseGraph.add_relative_edge`); its backend edge id.

        Satisfied when N_a = N_b · b_T_a for the first nodes N of the views: `b_T_a` is a 4x4
        similarity whose translation is in view b's first-node units (its first pass's units; the
        Sim(3) scale of b_T_a is the ratio of the two first nodes' units). Trusted (never
        down-weighted) by default. None without a backend (`pgo: false`) or while a view has no node.
        """
        if self.backend is None or not (self.views[view_a].nodes and self.views[view_b].nodes):
            return None
        ids = self.backend_ids([self.views[view_a].nodes[0], self.views[view_b].nodes[0]])
        if len(ids) < 2:
            return None
        edge = self.backend.add_relative_edge(ids[0], ids[1], b_T_a, information, scale_information, trusted=trusted)
        self.edge_count += 1
        return edge

    def implied_pose(self, i: int, j: int, pair: PairResult) -> tuple[np.ndarray, float]:
        """(world_T_cam Sim(3) of view i as pass (i, j) places it from view j's current pose, median depth).

        View j's node of this pass would be its first node scaled by the depth ratio (as `add_pass`
        makes it), and i sits at that node times T_ij. The median depth of view i's pointmap, in
        world units, gives the pass's disagreements a scale. Nothing is added to the graph.
        """
        record = self.views[j]
        first = record.first_maps()
        if first is None:  # j's first node: it starts at the identity (view 0)
            world_T_j = np.eye(4)
        else:
            scale, _ = depth_scale(pair.pts3d_j[..., 2], pair.conf_j, first.depth, first.conf)
            world_T_j = self.node_poses[record.nodes[0]] @ sim3.from_scale(scale)
        world_T_i = world_T_j @ pair.pose_ij.astype(np.float64)
        world_per_unit = float(sim3.scale(world_T_j))
        return world_T_i, float(np.median(pair.pts3d_i[..., 2])) * world_per_unit

    def _add_node(self, view: int, partner: int, depth: np.ndarray, conf: np.ndarray, shared_K: PassIntrinsics) -> int:
        record = self.views[view]
        conf = np.ascontiguousarray(conf)
        mean_conf = float(np.vdot(conf.ravel(), _ones(conf.size, conf.dtype))) / conf.size
        # strictly greater: on ties the earlier node stays best, as the official view_to_best_node
        is_best = mean_conf > record.best_mean_conf
        scratch = self._scratch(depth.shape, np.result_type(depth, conf))
        if record.first is None or is_best:
            depth = np.array(depth, order="C")  # kept: its own copy, not a view into the pass's pointmap
        else:
            np.copyto(scratch[2], depth)  # only read by the scale edge below
            depth = scratch[2]
        maps = NodeMaps(depth=depth, conf=conf, mean_conf=mean_conf)
        node = len(self.node_views)
        self.node_views.append(view)
        if record.first is None:
            record.first = maps
            self.node_poses.append(np.eye(4))
        else:
            first = record.first_maps()
            scale, scale_conf = depth_scale(maps.depth, maps.conf, first.depth, first.conf, scratch[:2])
            self.node_poses.append(self.node_poses[record.nodes[0]] @ sim3.from_scale(scale))
            self._pending_edges.append(("scale", node, record.nodes[0], scale, scale_conf))
        record.nodes.append(node)
        record.partners.append(partner)
        if is_best:
            record.best_node = node
            record.best = dataclasses.replace(maps, intrinsics=shared_K)
            record.best_mean_conf = mean_conf
            self._unsettled_views.add(view)
        return node

    def _scratch(self, map_shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
        """Three reusable (H, W) buffers for per-node temporaries (single-threaded: `add_pass` only)."""
        shape = (3, *map_shape)
        if self._buffers is None or self._buffers.shape != shape or self._buffers.dtype != dtype:
            self._buffers = np.empty(shape, dtype=dtype)
        return self._buffers

    def window_nodes(self, first_view: int, extra_views: set[int]) -> list[int]:
        """Node ids of views first_view.. plus every node of `extra_views` (loop-related)."""
        views = set(range(max(0, first_view), self.view_count)) | extra_views
        return sorted(node for view in views for node in self.views[view].nodes)

    def pull_poses(self, nodes: list[int] | None = None) -> None:
        """Copy optimised poses back from the backend (all nodes, or the given ones)."""
        if self.backend is None:
            return
        # nodes of a pass interrupted before its flush have no backend id yet: they keep their pose
        mirrored = len(self._backend_ids)
        for node in range(mirrored) if nodes is None else nodes:
            if node < mirrored:
                self.node_poses[node] = np.asarray(self.backend.pose(self._backend_ids[node]), dtype=np.float64)

    def backend_ids(self, nodes: list[int]) -> list[int]:
        """Backend ids of our node ids (identical when the backend numbers from 0); unmirrored ones skipped."""
        mirrored = len(self._backend_ids)
        return [self._backend_ids[node] for node in nodes if node < mirrored]

    def best_pose(self, view: int) -> np.ndarray:
        """Sim(3) world_T_cam of the view's best node (identity for a view with no node yet)."""
        node = self.views[view].best_node
        return self.node_poses[node] if node >= 0 else np.eye(4)

    def view_partners(self) -> dict[int, list[int]]:
        """The official view_graph: view -> partner view of each of its nodes."""
        return {view: list(record.partners) for view, record in enumerate(self.views)}
