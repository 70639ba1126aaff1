"""The sparse LM against ground truth and against an independent dense reference LM."""

from __future__ import annotations

import multiprocessing
import threading

import numpy as np
import pytest

from vista_edge.geometry import sim3
from vista_edge.posegraph import LMParams, PoseGraph, RobustKernel, StopReason, factors, rows
from vista_edge.posegraph.normal_equations import HAVE_CHOLMOD, NormalEquations, resolve_solver
from vista_edge.posegraph.synthetic import NOISE_FREE, GraphNoise, make_graph

SMALL = {"neighbors": 2, "loop_every": 2, "loop_edges": 1, "loop_min_gap": 4, "loop_radius_m": 1.5, "step_m": 2.0}


def dense_reference_lm(poses: np.ndarray, free: list[int], edges: factors.EdgeSet, iters: int = 60) -> np.ndarray:
    """Textbook dense LM with central-difference Jacobians of the left perturbation N ← Exp(δ)N."""
    poses = poses.copy()
    sqrt_w = np.sqrt(edges.weight)

    def stacked_residual(p: np.ndarray) -> np.ndarray:
        return (sqrt_w * sim3.log(edges.measurement @ np.linalg.inv(p[edges.a]) @ p[edges.b])).reshape(-1)

    def perturbed(p: np.ndarray, delta: np.ndarray) -> np.ndarray:
        out = p.copy()
        out[free] = sim3.exp(delta.reshape(-1, 7)) @ p[free]
        return out

    lam, h = 1e-3, 1e-6
    cost = float(stacked_residual(poses) @ stacked_residual(poses))
    for _ in range(iters):
        r = stacked_residual(poses)
        J = np.stack(
            [
                (stacked_residual(perturbed(poses, h * e)) - stacked_residual(perturbed(poses, -h * e))) / (2 * h)
                for e in np.eye(7 * len(free))
            ],
            axis=1,
        )
        A, b = J.T @ J, -J.T @ r
        while lam < 1e12:
            delta = np.linalg.solve(A + lam * np.diag(np.diag(A)), b)
            candidate = perturbed(poses, delta)
            new_cost = float(stacked_residual(candidate) @ stacked_residual(candidate))
            if new_cost < cost:
                poses, cost, lam = candidate, new_cost, max(lam / 10, 1e-12)
                break
            lam *= 10
        else:
            break
    return poses


def perturbed(world_T_nodes: np.ndarray, rng: np.random.Generator, sd: float) -> np.ndarray:
    """The poses moved by random Sim(3) offsets, except node 0 (the gauge)."""
    out = world_T_nodes @ sim3.exp(sd * rng.standard_normal((len(world_T_nodes), 7)))
    out[0] = world_T_nodes[0]
    return out


@pytest.mark.parametrize("linear_solver", ["auto", "frontal", "splu"])
def test_noise_free_graph_recovers_ground_truth(linear_solver):
    synthetic = make_graph(60, seed=3, noise=NOISE_FREE)
    g = synthetic.build(perturbed(synthetic.node_gt, np.random.default_rng(0), sd=0.05))
    assert np.abs(g.poses() - synthetic.node_gt).max() > 1e-2
    report = g.optimize(linear_solver=linear_solver)
    assert report.cost_after < 1e-20
    assert np.abs(g.poses() - synthetic.node_gt).max() < 1e-9


@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_graph_reaches_the_dense_reference_optimum(seed):
    synthetic = make_graph(10, seed=seed, **SMALL)
    assert (synthetic.edge_kind == "loop").any()
    g = synthetic.build()
    edges = g.edges()
    free = list(range(1, g.num_nodes))
    reference = dense_reference_lm(g.poses(), free, edges)
    reference_cost = float(np.sum(factors.squared_norms(factors.residuals(reference, edges), edges.weight)))
    report = g.optimize(rel_cost_tol=1e-12)  # to the last digits (the default stops at GTSAM's 1e-5)
    assert report.cost_after <= report.cost_before
    assert abs(report.cost_after - reference_cost) <= 1e-8 * reference_cost
    assert abs(g.cost() - report.cost_after) <= 1e-12 * reference_cost
    np.testing.assert_allclose(g.poses(), reference, atol=1e-5)


def test_partial_window_matches_the_dense_reference_with_the_same_fixed_nodes():
    """Edges with one fixed endpoint keep their own weights (the official code misaligns them)."""
    synthetic = make_graph(10, seed=4, **SMALL)
    g = synthetic.build()
    edges = g.edges()
    free = g.window(first_view=5)
    assert 0 < len(free) < g.num_nodes - 1
    assert len(np.unique(edges.weight[:, 0])) > 2  # distinct confidences, so misalignment would show
    active = np.isin(edges.a, free) | np.isin(edges.b, free)
    reference = dense_reference_lm(g.poses(), free, edges.subset(active))
    before = g.poses()
    g.optimize(free=free, rel_cost_tol=1e-12)
    fixed = np.setdiff1d(np.arange(g.num_nodes), free)
    np.testing.assert_array_equal(g.poses()[fixed], before[fixed])
    np.testing.assert_allclose(g.poses(), reference, atol=1e-5)


def test_window_covering_everything_equals_full_optimisation():
    synthetic = make_graph(40, seed=5)
    full, windowed = synthetic.build(), synthetic.build()
    full_report = full.optimize()
    window_report = windowed.optimize(free=windowed.window(first_view=0))
    assert window_report.cost_after == pytest.approx(full_report.cost_after, rel=1e-12)
    np.testing.assert_allclose(windowed.poses(), full.poses(), atol=1e-10)


def test_window_selects_recent_views_and_loop_views():
    synthetic = make_graph(30, seed=6)
    g = synthetic.build()
    free = set(g.window(first_view=20, extra_views=[3]))
    views = {g.view(n) for n in free}
    assert views == set(range(20, 30)) | {3}
    assert free == {n for n in range(g.num_nodes) if g.view(n) >= 20 or g.view(n) == 3}


def test_never_returns_a_costlier_solution():
    synthetic = make_graph(30, seed=7)
    g = synthetic.build()
    g.optimize(rel_cost_tol=1e-12)
    at_optimum = g.poses()
    for max_iters in (1, 3):
        report = g.optimize(max_iters=max_iters)
        assert report.cost_after <= report.cost_before
    np.testing.assert_allclose(g.poses(), at_optimum, atol=1e-6)  # only the last digits still move
    report = g.optimize(max_iters=0)
    assert report.cost_after == report.cost_before and report.stop_reason is StopReason.MAX_ITERATIONS


def test_every_component_without_a_fixed_node_gets_a_gauge():
    g = PoseGraph()
    make_graph(12, seed=8).add_to(g)
    second = make_graph(12, seed=9).add_to(g, view_offset=100)
    lonely = g.add_node(500, np.eye(4))
    gauges = [0, second, lonely]
    before = g.poses()
    report = g.optimize()
    assert report.num_free_nodes == g.num_nodes - 3
    np.testing.assert_array_equal(g.poses()[gauges], before[gauges])
    assert report.cost_after < 0.5 * report.cost_before
    assert report.stop_reason in (StopReason.CONVERGED_COST, StopReason.CONVERGED_STEP, StopReason.CONVERGED_GRADIENT)
    # An explicit free set touching no fixed node also gets a gauge (its lowest node).
    report = g.optimize(free=range(second, lonely))
    assert report.num_free_nodes == lonely - second - 1
    # ...but not when it touches a fixed node.
    assert g.optimize(free=range(second + 1, lonely)).num_free_nodes == lonely - second - 1


def test_outlier_loop_with_a_robust_kernel_keeps_the_trajectory():
    clean = make_graph(120, seed=10, noise=GraphNoise(outlier_fraction=0.0))
    g = clean.build()
    reference = clean.build()
    reference.optimize()
    # A confident loop between two far-apart views that claims they coincide.
    far_a = int(clean.view_first_node[100])
    far_b = int(clean.view_first_node[10])
    g.add_pose_edge(far_a, far_b, np.eye(4), conf=1.5, loop=True)
    plain_graph = clean.build()
    plain_graph.add_pose_edge(far_a, far_b, np.eye(4), conf=1.5, loop=True)
    plain_graph.optimize()
    g.optimize(robust=RobustKernel("cauchy", k=0.05))
    first = clean.view_first_node
    error_robust = np.linalg.norm(g.poses()[first, :3, 3] - reference.poses()[first, :3, 3], axis=1).max()
    error_plain = np.linalg.norm(plain_graph.poses()[first, :3, 3] - reference.poses()[first, :3, 3], axis=1).max()
    assert error_plain > 0.1
    assert error_robust < 0.05 * error_plain


@pytest.mark.skipif(not HAVE_CHOLMOD, reason="scikit-sparse (optional extra) not installed")
def test_cholmod_and_superlu_reach_the_same_optimum():
    synthetic = make_graph(50, seed=11)
    with_cholmod, with_splu = synthetic.build(), synthetic.build()
    r1 = with_cholmod.optimize(linear_solver="cholmod")
    r2 = with_splu.optimize(linear_solver="splu")
    assert r1.cost_after == pytest.approx(r2.cost_after, rel=1e-10)
    np.testing.assert_allclose(with_cholmod.poses(), with_splu.poses(), atol=1e-8)


def test_realtime_preset_and_report_fields():
    synthetic = make_graph(40, seed=12)
    g = synthetic.build()
    report = g.optimize(params=LMParams.realtime())
    assert report.iterations <= 10
    assert report.cost_after < report.cost_before
    assert report.time_s > 0 and report.factorizations >= 1
    assert report.num_edges == g.num_edges and report.num_free_nodes == g.num_nodes - 1


@pytest.mark.parametrize("linear_solver", ["auto", "frontal", "splu"])
@pytest.mark.parametrize("first_view", [None, 18])
def test_eliminating_pass_nodes_solves_the_same_normal_equations(linear_solver, first_view):
    """The Schur-condensed solve equals a dense solve of the full damped H (all free, and a window)."""
    synthetic = make_graph(30, seed=13)
    g = synthetic.build()
    edges = g.edges()
    free = np.arange(1, g.num_nodes) if first_view is None else np.array(g.window(first_view=first_view))
    index = np.full(g.num_nodes, -1)
    index[free] = np.arange(len(free))
    active = (index[edges.a] >= 0) | (index[edges.b] >= 0)
    edges = edges.subset(active)
    _, jacobian_b = factors.residuals_and_jacobians(g.poses(), edges)
    blocks = np.swapaxes(jacobian_b, 1, 2) @ (edges.weight[:, :, None] * jacobian_b)
    dense = np.zeros((7 * len(free), 7 * len(free)))
    for a, b, M in zip(index[edges.a], index[edges.b], blocks, strict=True):
        for row, col, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            if row >= 0 and col >= 0:
                dense[7 * row : 7 * row + 7, 7 * col : 7 * col + 7] += sign * M
    rng = np.random.default_rng(0)
    damping = 1e-3 * np.diag(dense) + 1e-9
    rhs = rng.standard_normal(len(dense))
    expected = np.linalg.solve(dense + np.diag(damping), rhs)
    solver = resolve_solver(linear_solver)
    for eliminate in (True, False):
        system = NormalEquations(index[edges.a], index[edges.b], len(free), solver, eliminate=eliminate)
        assembled = system.blocks(blocks)
        np.testing.assert_allclose(system.diagonal(assembled), np.diag(dense), rtol=1e-12, atol=1e-12)
        system.factorize(assembled, damping)
        np.testing.assert_allclose(system.solve(rhs), expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())
        if eliminate:
            assert system.num_core < 0.35 * len(free)
        else:
            assert system.num_core == len(free)


def test_threaded_row_work_gives_the_serial_result_bit_for_bit(monkeypatch):
    """Splitting residuals, Jacobians, Schur terms and updates over threads changes no digit."""
    synthetic = make_graph(60, seed=14)
    serial, threaded = synthetic.build(), synthetic.build()
    monkeypatch.setattr(rows, "PARALLEL_MIN_ROWS", 1_000_000)
    serial_report = serial.optimize(rel_cost_tol=1e-9)
    monkeypatch.setattr(rows, "PARALLEL_MIN_ROWS", 1)
    monkeypatch.setattr(rows, "WORKERS", 3)
    threaded_report = threaded.optimize(rel_cost_tol=1e-9)
    assert threaded_report.cost_after == serial_report.cost_after
    assert threaded_report.iterations == serial_report.iterations
    np.testing.assert_array_equal(threaded.poses(), serial.poses())


def test_map_rows_covers_every_row_once_and_keeps_tuples(monkeypatch):
    monkeypatch.setattr(rows, "PARALLEL_MIN_ROWS", 1)
    monkeypatch.setattr(rows, "WORKERS", 3)
    values = np.arange(10.0)
    doubled, squared = rows.map_rows(lambda r: (2 * values[r], values[r] ** 2), len(values))
    np.testing.assert_array_equal(doubled, 2 * values)
    np.testing.assert_array_equal(squared, values**2)
    np.testing.assert_array_equal(rows.map_rows(lambda r: values[r] + 1, len(values)), values + 1)


def test_a_forked_child_gets_its_own_row_threads(monkeypatch):
    """The live runtime forks its keyframe process; a pool inherited without threads would hang."""
    monkeypatch.setattr(rows, "PARALLEL_MIN_ROWS", 1)
    monkeypatch.setattr(rows, "WORKERS", 2)
    rows._pool.cache_clear()
    barrier = threading.Barrier(2)
    list(rows._pool().map(lambda _: barrier.wait(timeout=10), range(2)))  # both threads alive, now idle
    context = multiprocessing.get_context("fork")
    with context.Pool(1) as child:
        result = child.apply_async(_row_sum_in_child)
        assert result.get(timeout=30) == 28.0


def _row_sum_in_child() -> float:
    rows.PARALLEL_MIN_ROWS = 1
    values = np.arange(8.0)
    return float(rows.map_rows(lambda r: values[r], len(values)).sum())
