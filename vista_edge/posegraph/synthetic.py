"""Synthetic ViSTA-style pose graphs with exact ground truth, for tests and `benchmarks/pgo.py`.

Built the way the official pipeline builds its graph (OFFICIAL_FACTS §4): a room-scale loop
trajectory walked several times (revisits), passes (i, j) with the `neighbors` previous views and
loop passes to spatially close, temporally distant views. Each pass carries its own unknown scale
λ_p (its translation and pointmaps are in that scale), so both of its nodes have scale 1/λ_p, and
scale edges from a view's later nodes to its first node reconcile them. Initial poses are chained
exactly as the official code does (so they drift). A few loop passes are outliers.

`make_family_graph` builds the benchmark's graph families: a given share of all passes being loop
passes (5 / 15 / 35 %) and a given share of the loop passes confidently wrong (0 / 1 %), at any size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.geometry import sim3, so3
from vista_edge.posegraph.graph import PoseGraph


@dataclass(frozen=True)
class GraphNoise:
    """Measurement noise of a synthetic graph (all standard deviations)."""

    rotation_rad: float = np.deg2rad(0.5)
    translation_rel: float = 0.01  # fraction of the pass' baseline
    translation_abs: float = 0.002  # metres, in the pass' scale
    pass_log_scale: float = 0.15  # spread of the unknown per-pass scale λ_p
    scale_edge_log: float = 0.01  # noise of the depth-ratio scale measurement
    outlier_fraction: float = 0.01  # loop passes replaced by a wrong relative pose


NOISE_FREE = GraphNoise(0.0, 0.0, 0.0, 0.15, 0.0, 0.0)


@dataclass(frozen=True)
class SyntheticGraph:
    """A graph as plain arrays: nodes (M,), edges (E,), and per-view ground truth world_T_cam (V, 4, 4)."""

    node_view: np.ndarray  # (M,) view of each node
    node_gt: np.ndarray  # (M, 4, 4) exact Sim(3) node poses (scale 1/λ_p of the node's pass)
    node_init: np.ndarray  # (M, 4, 4) initial poses, chained as the official code does
    edge_a: np.ndarray  # (E,)
    edge_b: np.ndarray  # (E,)
    edge_kind: np.ndarray  # (E,) "pose" | "loop" | "scale"
    edge_transform: np.ndarray  # (E, 4, 4) b_T_a for pose/loop edges; Sim3(s) for scale edges
    edge_scale: np.ndarray  # (E,) measured scale (scale edges; 1 otherwise)
    edge_conf: np.ndarray  # (E,) pose confidence or scale-edge confidence
    edge_outlier: np.ndarray  # (E,) bool
    view_gt: np.ndarray  # (V, 4, 4) ground-truth world_T_cam (SE(3))
    view_first_node: np.ndarray  # (V,) first node of each view

    def build(self, world_T_nodes: np.ndarray | None = None) -> PoseGraph:
        """A PoseGraph with every node and edge, starting from `world_T_nodes` (default: the chained init)."""
        graph = PoseGraph()
        self.add_to(graph, world_T_nodes)
        return graph

    def add_to(self, graph: PoseGraph, world_T_nodes: np.ndarray | None = None, view_offset: int = 0) -> int:
        """Append this graph's nodes (views shifted by `view_offset`) and edges to `graph`; returns the node offset."""
        offset = graph.num_nodes
        poses = self.node_init if world_T_nodes is None else world_T_nodes
        for view, pose in zip(self.node_view.tolist(), poses, strict=True):
            graph.add_node(view + view_offset, pose)
        for a, b, kind, T, s, c in zip(
            self.edge_a.tolist(),
            self.edge_b.tolist(),
            self.edge_kind.tolist(),
            self.edge_transform,
            self.edge_scale.tolist(),
            self.edge_conf.tolist(),
            strict=True,
        ):
            if kind == "scale":
                graph.add_scale_edge(a + offset, b + offset, s, c)
            else:
                graph.add_pose_edge(a + offset, b + offset, T, c, loop=kind == "loop")
        return offset


def room_trajectory(num_views: int, rng: np.random.Generator, step_m: float = 0.15) -> np.ndarray:
    """Hand-held-like laps of a 5 m x 3 m room (world_T_cam (V, 4, 4)): heading along the path, wobble."""
    circumference = 2 * np.pi * np.sqrt((2.5**2 + 1.5**2) / 2)
    u = np.arange(num_views) * step_m / circumference * 2 * np.pi
    position = np.stack([2.5 * np.cos(u), 1.5 * np.sin(u), 1.2 + 0.1 * np.sin(3 * u)], axis=-1)
    position += 0.03 * rng.standard_normal(position.shape)
    yaw = u + np.pi / 2 + 0.1 * np.sin(0.7 * u)
    # Camera looks along +z; base frame: z forward (heading), x right, y down.
    heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], -1)
    down = np.broadcast_to([0.0, 0.0, -1.0], heading.shape)
    right = np.cross(down, heading)
    R_base = np.stack([right, down, heading], axis=-1)
    wobble = so3.exp(np.deg2rad(3.0) * rng.standard_normal((num_views, 3)))
    return sim3.from_rotation_translation_scale(R_base @ wobble, position, 1.0)


def _similarity(T: np.ndarray, s: float) -> np.ndarray:
    out = T.copy()
    out[:3, :3] *= s
    return out


def make_graph(
    num_views: int,
    seed: int = 0,
    neighbors: int = 3,
    noise: GraphNoise | None = None,
    loop_every: int = 4,
    loop_edges: int = 2,
    loop_min_gap: int = 40,
    loop_radius_m: float = 0.4,
    step_m: float = 0.15,
) -> SyntheticGraph:
    """A ViSTA-style graph over `num_views` views of `room_trajectory` (deterministic in `seed`)."""
    noise = noise or GraphNoise()
    rng = np.random.default_rng(seed)
    view_gt = room_trajectory(num_views, rng, step_m)
    positions = view_gt[:, :3, 3]
    passes: list[tuple[int, int, bool]] = []
    for i in range(1, num_views):
        passes += [(i, j, False) for j in range(max(0, i - neighbors), i)]
        if i % loop_every == 0 and i > loop_min_gap:
            distance = np.linalg.norm(positions[: i - loop_min_gap] - positions[i], axis=1)
            close = np.flatnonzero(distance < loop_radius_m)
            chosen: list[int] = []
            for j in close[np.argsort(distance[close])].tolist():
                if all(abs(j - c) > loop_min_gap for c in chosen):
                    chosen.append(j)
                if len(chosen) == loop_edges:
                    break
            passes += [(i, j, True) for j in chosen]
    return _build(view_gt, passes, None, noise, rng)


def make_family_graph(
    num_views: int, loop_fraction: float, outlier_fraction: float, seed: int = 0, neighbors: int = 3
) -> SyntheticGraph:
    """A graph of the benchmark families: `loop_fraction` of all passes are loop passes, and
    `outlier_fraction` of the loop passes (at least one when > 0) are confidently wrong.

    Steps of 0.15 m, longer on small graphs so that the room is walked at least 4 times (every
    size has revisits); each view after the first half lap gets loop
    passes to earlier views closer than 1.5 steps + 0.25 m and at least half a lap back, as many as
    the share needs (stochastic rounding, spread evenly over the views that have candidates).
    """
    if not 0.0 <= loop_fraction < 1.0 or not 0.0 <= outlier_fraction <= 1.0:
        raise ValueError("loop_fraction must be in [0, 1) and outlier_fraction in [0, 1]")
    rng = np.random.default_rng(seed)
    circumference = 2 * np.pi * np.sqrt((2.5**2 + 1.5**2) / 2)
    step_m = max(0.15, 4 * circumference / num_views)
    view_gt = room_trajectory(num_views, rng, step_m)
    positions = view_gt[:, :3, 3]
    lap = circumference / step_m
    min_gap = max(neighbors + 1, int(lap / 2))
    radius = 1.5 * step_m + 0.25
    neighbour_passes = sum(min(i, neighbors) for i in range(1, num_views))
    wanted = loop_fraction / (1.0 - loop_fraction) * neighbour_passes
    candidates = [
        np.flatnonzero(np.linalg.norm(positions[: max(0, i - min_gap)] - positions[i], axis=1) < radius)
        for i in range(num_views)
    ]
    eligible = sum(len(c) > 0 for c in candidates)
    per_view = wanted / max(eligible, 1)
    passes: list[tuple[int, int, bool]] = []
    for i in range(1, num_views):
        passes += [(i, j, False) for j in range(max(0, i - neighbors), i)]
        if len(candidates[i]):
            count = min(len(candidates[i]), int(per_view) + int(rng.uniform() < per_view % 1.0))
            passes += [(i, int(j), True) for j in np.sort(rng.choice(candidates[i], count, replace=False))]
    loops = np.flatnonzero([loop for _, _, loop in passes])
    outliers = np.zeros(len(passes), dtype=bool)
    if outlier_fraction > 0 and len(loops):
        count = max(1, round(outlier_fraction * len(loops)))
        outliers[rng.choice(loops, count, replace=False)] = True
    return _build(view_gt, passes, outliers, GraphNoise(outlier_fraction=0.0), rng)


def _build(
    view_gt: np.ndarray,
    passes: list[tuple[int, int, bool]],
    outliers: np.ndarray | None,
    noise: GraphNoise,
    rng: np.random.Generator,
) -> SyntheticGraph:
    """Nodes, edges and chained initial poses of `passes` (i, j, loop) in order; `outliers` marks wrong
    passes (None: each loop pass is one with probability noise.outlier_fraction)."""
    builder = _Builder(view_gt, noise, rng)
    for index, (i, j, loop) in enumerate(passes):
        builder.add_pass(i, j, loop, None if outliers is None else bool(outliers[index]))
    return builder.graph()


class _Builder:
    """The graph as it grows, pass by pass; each pass draws its noise in a fixed order (seeded graphs repeat)."""

    def __init__(self, view_gt: np.ndarray, noise: GraphNoise, rng: np.random.Generator) -> None:
        self.view_gt, self.noise, self.rng = view_gt, noise, rng
        self.node_view: list[int] = []
        self.node_gt: list[np.ndarray] = []
        self.node_init: list[np.ndarray] = []
        self.first_node = np.full(len(view_gt), -1)
        self.edges: list[tuple[int, int, str, np.ndarray, float, float, bool]] = []
        self.first_node[0] = self._add_node(0, 1.0, view_gt[0].copy())

    def _add_node(self, view: int, inv_scale: float, init: np.ndarray) -> int:
        self.node_view.append(view)
        self.node_gt.append(_similarity(self.view_gt[view], inv_scale))
        self.node_init.append(init)
        return len(self.node_view) - 1

    def _later_node(self, view: int, inv_scale: float) -> int:
        """A second or later node of `view`, with its scale edge to the first node."""
        f = self.first_node[view]
        true_ratio = inv_scale / sim3.scale(self.node_gt[f])
        s = float(true_ratio * np.exp(self.noise.scale_edge_log * self.rng.standard_normal()))
        n = self._add_node(view, inv_scale, self.node_init[f] @ _similarity(np.eye(4), s))
        self.edges.append((n, f, "scale", _similarity(np.eye(4), s), s, float(self.rng.uniform(3.0, 10.0)), False))
        return n

    def _measure(self, i: int, j: int, lam: float, loop: bool, wrong: bool | None) -> tuple[np.ndarray, bool]:
        """The pass's noisy j_T_i in its scale `lam`, replaced by a wrong one for an outlier."""
        noise, rng = self.noise, self.rng
        j_T_i = sim3.inverse(self.view_gt[j]) @ self.view_gt[i]
        measured = j_T_i.copy()
        measured[:3, :3] = j_T_i[:3, :3] @ so3.exp(noise.rotation_rad * rng.standard_normal(3))
        baseline = np.linalg.norm(j_T_i[:3, 3])
        sd = noise.translation_rel * baseline + noise.translation_abs
        measured[:3, 3] = lam * (j_T_i[:3, 3] + sd * rng.standard_normal(3))
        outlier = (loop and rng.uniform() < noise.outlier_fraction) if wrong is None else wrong
        if outlier:
            measured[:3, :3] = measured[:3, :3] @ so3.exp(np.deg2rad(25.0) * rng.standard_normal(3))
            measured[:3, 3] += lam * 0.5 * rng.standard_normal(3)
        return measured, outlier

    def add_pass(self, i: int, j: int, loop: bool, wrong: bool | None) -> None:
        lam = float(np.exp(self.noise.pass_log_scale * self.rng.standard_normal()))
        measured, outlier = self._measure(i, j, lam, loop, wrong)
        inv_scale = 1.0 / lam
        if self.first_node[i] < 0:  # new view: N_i = N_j' · T_ij, N_j' created first in this pass
            nj = self._later_node(j, inv_scale)
            ni = self._add_node(i, inv_scale, self.node_init[nj] @ measured)
            self.first_node[i] = ni
        else:
            ni = self._later_node(i, inv_scale)
            nj = self._later_node(j, inv_scale)
        conf = float(self.rng.uniform(0.8, 1.6))
        self.edges.append((ni, nj, "loop" if loop else "pose", measured, 1.0, conf, outlier))

    def graph(self) -> SyntheticGraph:
        a, b, kind, T, s, c, out = zip(*self.edges, strict=True)
        return SyntheticGraph(
            np.array(self.node_view),
            np.array(self.node_gt),
            np.array(self.node_init),
            np.array(a),
            np.array(b),
            np.array(kind),
            np.array(T),
            np.array(s),
            np.array(c),
            np.array(out),
            self.view_gt,
            self.first_node,
        )
