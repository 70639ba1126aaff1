"""The NumPy/SciPy frontal Cholesky (nested dissection + dense fronts) and the graph families."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.posegraph import frontal
from vista_edge.posegraph.synthetic import make_family_graph


def _random_block_spd(nodes: int, extra_edges: int, block: int, seed: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(node pattern with diagonal, SPD scalar matrix on it): a chain plus random long edges."""
    rng = np.random.default_rng(seed)
    a = np.r_[np.arange(nodes - 1), rng.integers(0, nodes, extra_edges)]
    b = np.r_[np.arange(1, nodes), rng.integers(0, nodes, extra_edges)]
    keep = a != b
    a, b = a[keep], b[keep]
    rows, cols = np.r_[a, b, np.arange(nodes)], np.r_[b, a, np.arange(nodes)]
    pattern = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(nodes, nodes)).tocsr()
    pattern = sp.csr_matrix((np.ones_like(pattern.data), pattern.indices, pattern.indptr), shape=(nodes, nodes))
    pattern.sort_indices()
    # J has one 7-row block per edge with blocks (X, -Y) on its endpoints: H = JᵀJ + I is SPD with that pattern.
    J = sp.lil_matrix((block * len(a), block * nodes))
    for e, (i, j) in enumerate(zip(a.tolist(), b.tolist(), strict=True)):
        J[e * block : (e + 1) * block, i * block : (i + 1) * block] = rng.standard_normal((block, block))
        J[e * block : (e + 1) * block, j * block : (j + 1) * block] = rng.standard_normal((block, block))
    H = (J.T @ J + sp.identity(block * nodes)).tocsr()
    return pattern, H


@settings(max_examples=25, deadline=None)
@given(
    nodes=st.integers(1, 90),
    extra=st.integers(0, 60),
    block=st.sampled_from([1, 3, 7]),
    seed=st.integers(0, 2**31 - 1),
)
def test_frontal_cholesky_solves_like_a_dense_solve(nodes, extra, block, seed):
    pattern, H = _random_block_spd(nodes, extra, block, seed)
    order, factor = frontal.analyze(pattern.indptr, pattern.indices, block)
    assert np.array_equal(np.sort(order), np.arange(nodes))  # a permutation
    scalar = (order[:, None] * block + np.arange(block)).reshape(-1)
    permuted = H[scalar][:, scalar].tocsr()
    permuted.sort_indices()
    factor.factorize(permuted)
    rhs = np.random.default_rng(seed).standard_normal(block * nodes)
    expected = np.linalg.solve(permuted.toarray(), rhs)
    x = factor.solve(rhs)
    assert np.all(np.isfinite(x))
    np.testing.assert_allclose(x, expected, rtol=1e-8, atol=1e-10 * max(1.0, np.abs(expected).max()))


def test_frontal_cholesky_refuses_an_indefinite_matrix():
    pattern, H = _random_block_spd(40, 10, 7, 0)
    H = H - 1e3 * sp.identity(H.shape[0])
    order, factor = frontal.analyze(pattern.indptr, pattern.indices, 7)
    scalar = (order[:, None] * 7 + np.arange(7)).reshape(-1)
    with pytest.raises(frontal.NotPositiveDefiniteError):
        factor.factorize(H[scalar][:, scalar].tocsr())


def test_nested_dissection_of_a_long_ring_fills_little():
    """A ring of 2000 nodes: separators of two nodes, so the factor stays O(n) (a min-degree-free check)."""
    n = 2000
    i = np.arange(n)
    pattern = sp.csr_matrix((np.ones(3 * n), (np.r_[i, i, i], np.r_[i, (i + 1) % n, (i - 1) % n])), shape=(n, n))
    pattern.sort_indices()
    _, factor = frontal.analyze(pattern.indptr, pattern.indices, 1)
    assert factor.flops < 200 * n


@pytest.mark.parametrize(("loop_fraction", "outlier_fraction"), [(0.05, 0.0), (0.15, 0.01), (0.35, 0.01)])
def test_family_graphs_have_the_asked_loop_and_outlier_shares(loop_fraction, outlier_fraction):
    graph = make_family_graph(300, loop_fraction, outlier_fraction, seed=1)
    loops = graph.edge_kind == "loop"
    passes = loops | (graph.edge_kind == "pose")
    assert loops.sum() / passes.sum() == pytest.approx(loop_fraction, abs=0.02)
    assert graph.edge_outlier[~loops].sum() == 0
    if outlier_fraction:
        assert graph.edge_outlier.sum() == max(1, round(outlier_fraction * loops.sum()))
    else:
        assert graph.edge_outlier.sum() == 0


def test_frontal_and_superlu_reach_the_same_optimum_on_a_loop_heavy_graph():
    """The fast path every install gets, against SuperLU, on the 35 % loop family (CI runs it)."""
    synthetic = make_family_graph(150, 0.35, 0.01, seed=2)
    with_frontal, with_splu = synthetic.build(), synthetic.build()
    r1 = with_frontal.optimize(linear_solver="frontal", rel_cost_tol=1e-10)
    r2 = with_splu.optimize(linear_solver="splu", rel_cost_tol=1e-10)
    assert r1.cost_after == pytest.approx(r2.cost_after, rel=1e-8)
    np.testing.assert_allclose(with_frontal.poses(), with_splu.poses(), atol=1e-6)


def test_optimize_is_a_pure_function_and_apply_swaps_its_values():
    from vista_edge.posegraph import LMParams, optimize
    from vista_edge.posegraph.synthetic import make_graph

    synthetic = make_graph(40, seed=30)
    graph = synthetic.build()
    snapshot = graph.snapshot()
    initial = snapshot.world_T_nodes.copy()
    result = optimize(snapshot.factor_graph, initial, LMParams(rel_cost_tol=1e-9))
    np.testing.assert_array_equal(initial, snapshot.world_T_nodes)  # nothing mutated
    np.testing.assert_array_equal(graph.poses(), initial)
    assert result.cost < result.report.cost_before and result.iterations >= 1
    fixed = ~snapshot.free
    np.testing.assert_array_equal(result.values[fixed], initial[fixed])
    again = optimize(snapshot.factor_graph, initial, LMParams(rel_cost_tol=1e-9))
    np.testing.assert_array_equal(again.values, result.values)  # deterministic
    graph.optimize(rel_cost_tol=1e-9)
    np.testing.assert_allclose(graph.poses(), result.values, atol=1e-12)


def test_node_and_edge_storage_grows_past_its_capacity():
    from vista_edge.posegraph.synthetic import make_graph

    synthetic = make_graph(30, seed=31)  # ~200 nodes: several doublings from 16
    graph = synthetic.build()
    assert graph.num_nodes == len(synthetic.node_init) and graph.num_edges == len(synthetic.edge_a)
    np.testing.assert_array_equal(graph.poses(), synthetic.node_init)
    edges = graph.edges()
    np.testing.assert_array_equal(edges.a, synthetic.edge_a)
    assert graph.view(graph.num_nodes - 1) == synthetic.node_view[-1]
    edges.a[:] = 0  # a copy: the graph is unchanged
    assert graph.edges().a[-1] == synthetic.edge_a[-1]
