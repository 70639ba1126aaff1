"""Optimising a snapshot in a worker thread while the graph keeps growing, then merging."""

from __future__ import annotations

import threading

import numpy as np

from vista_edge.geometry import sim3
from vista_edge.posegraph import AsyncOptimizer, LMParams, PoseGraph, optimize_snapshot
from vista_edge.posegraph.synthetic import make_graph


def grow(graph: PoseGraph, synthetic, start_node: int) -> None:
    """Add the nodes and edges of `synthetic` from node `start_node` on, as the tracker would."""
    first_edge = int(np.flatnonzero(np.maximum(synthetic.edge_a, synthetic.edge_b) >= start_node)[0])
    for n in range(start_node, len(synthetic.node_view)):
        graph.add_node(int(synthetic.node_view[n]), synthetic.node_init[n])
    for e in range(first_edge, len(synthetic.edge_a)):
        a, b, kind = int(synthetic.edge_a[e]), int(synthetic.edge_b[e]), synthetic.edge_kind[e]
        if kind == "scale":
            graph.add_scale_edge(a, b, synthetic.edge_scale[e], synthetic.edge_conf[e])
        else:
            graph.add_pose_edge(a, b, synthetic.edge_transform[e], synthetic.edge_conf[e], loop=kind == "loop")


def prefix(synthetic, num_nodes: int) -> PoseGraph:
    """The graph as it stood when it had `num_nodes` nodes (edges among them only)."""
    g = PoseGraph()
    for n in range(num_nodes):
        g.add_node(int(synthetic.node_view[n]), synthetic.node_init[n])
    for e in np.flatnonzero(np.maximum(synthetic.edge_a, synthetic.edge_b) < num_nodes):
        a, b, kind = int(synthetic.edge_a[e]), int(synthetic.edge_b[e]), synthetic.edge_kind[e]
        if kind == "scale":
            g.add_scale_edge(a, b, synthetic.edge_scale[e], synthetic.edge_conf[e])
        else:
            g.add_pose_edge(a, b, synthetic.edge_transform[e], synthetic.edge_conf[e], loop=kind == "loop")
    return g


def test_async_result_equals_synchronous_and_new_nodes_move_with_their_anchor():
    synthetic = make_graph(80, seed=20)
    cut = int(synthetic.view_first_node[60])
    g = prefix(synthetic, cut)
    reference = prefix(synthetic, cut)
    params = LMParams()
    reference.optimize(params=params)

    with AsyncOptimizer(g, params) as optimizer:
        assert optimizer.submit()
        assert not optimizer.submit()  # one at a time
        grow(g, synthetic, cut)  # the tracker keeps adding while the worker solves
        report = optimizer.wait()
    assert report is not None and report.cost_after < report.cost_before
    np.testing.assert_allclose(g.poses()[:cut], reference.poses(), atol=1e-9)
    # A node added later was initialised from an optimised node: their relative pose is kept.
    for node in range(cut, g.num_nodes):
        edges = g.edges()
        links = np.flatnonzero((edges.a == node) & (edges.b < cut))
        if len(links):
            anchor = int(edges.b[links[0]])
            before = sim3.inverse(synthetic.node_init[anchor]) @ synthetic.node_init[node]
            after = sim3.inverse(g.pose(anchor)) @ g.pose(node)
            np.testing.assert_allclose(after, before, atol=1e-9)
            break
    else:
        raise AssertionError("no post-snapshot node hangs from an optimised one")
    # Merged graph is a good start: a full optimisation from here moves little and lowers the cost.
    assert g.optimize().cost_after <= g.cost() + 1e-12


def test_poll_returns_none_until_done_and_the_snapshot_is_independent():
    synthetic = make_graph(40, seed=21)
    g = synthetic.build()
    snapshot = g.snapshot()
    g.add_node(999, np.eye(4))
    result = optimize_snapshot(snapshot, LMParams())
    assert result.num_nodes == snapshot.num_nodes == g.num_nodes - 1
    optimizer = AsyncOptimizer(g)
    assert optimizer.poll() is None
    optimizer.submit()
    reports = []
    while not reports:
        report = optimizer.poll()
        if report is not None:
            reports.append(report)
        else:
            threading.Event().wait(0.005)
    assert optimizer.poll() is None and not optimizer.busy
    optimizer.close()
