"""Conventions of the public PoseGraph API, factor Jacobians, and the typed errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest

from vista_edge.errors import ConfigError, GraphError, VistaEdgeError
from vista_edge.geometry import sim3, so3
from vista_edge.posegraph import LMParams, PoseGraph, RobustKernel, factors


def random_similarity(rng: np.random.Generator, log_scale: float = 0.5) -> np.ndarray:
    return sim3.exp(np.r_[rng.standard_normal(3), rng.standard_normal(3), log_scale * rng.standard_normal()])


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    return sim3.from_rotation_translation_scale(so3.exp(rng.standard_normal(3)), rng.standard_normal(3), 1.0)


def test_pose_edge_is_satisfied_when_pose_a_equals_pose_b_times_measurement():
    rng = np.random.default_rng(0)
    g = PoseGraph()
    world_T_b, b_T_a = random_similarity(rng), random_rigid(rng)
    b = g.add_node(0, world_T_b)
    a = g.add_node(1, world_T_b @ b_T_a)
    g.add_pose_edge(a, b, b_T_a, conf=0.9)
    assert g.cost() < 1e-25
    g.add_pose_edge(b, a, b_T_a, conf=0.9)  # the other way round is not satisfied
    assert g.cost() > 1e-3


def test_scale_edge_is_satisfied_when_pose_a_equals_pose_b_times_scale():
    rng = np.random.default_rng(1)
    g = PoseGraph()
    world_T_first = random_similarity(rng)
    first = g.add_node(3, world_T_first)
    later = g.add_node(3, world_T_first @ sim3.from_rotation_translation_scale(np.eye(3), np.zeros(3), 1.7))
    g.add_scale_edge(later, first, 1.7, conf=5.0)
    assert g.cost() < 1e-25
    edges = g.edges()
    np.testing.assert_array_equal(edges.weight[0], [2, 2, 2, 2, 2, 2, 5.0])


def test_factor_jacobians_match_finite_differences_of_the_left_perturbation():
    rng = np.random.default_rng(2)
    poses = np.stack([random_similarity(rng) for _ in range(2)])
    edges = factors.EdgeSet(
        np.array([0]), np.array([1]), random_similarity(rng)[None], np.ones((1, 7)), np.zeros(1, dtype=bool)
    )
    _, jacobian_b = factors.residuals_and_jacobians(poses, edges)
    h = 1e-6
    for node, expected in ((1, jacobian_b[0]), (0, -jacobian_b[0])):
        columns = []
        for e in np.eye(7):
            plus, minus = poses.copy(), poses.copy()
            plus[node] = sim3.exp(h * e) @ poses[node]
            minus[node] = sim3.exp(-h * e) @ poses[node]
            columns.append((factors.residuals(plus, edges)[0] - factors.residuals(minus, edges)[0]) / (2 * h))
        np.testing.assert_allclose(np.stack(columns, axis=1), expected, atol=1e-7)


def test_optimize_with_nothing_to_do_returns_a_report():
    g = PoseGraph()
    g.add_node(0, np.eye(4))
    report = g.optimize()
    assert report.iterations == 0 and report.cost_after == 0.0


BAD_POSES = {
    "nan": np.full((4, 4), np.nan),
    "shape": np.eye(3),
    "last row": np.diag([1.0, 1.0, 1.0, 2.0]),
    "reflection": np.diag([1.0, 1.0, -1.0, 1.0]),
    "shear": np.array([[1.0, 0.3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    "text": "identity",
}


@pytest.mark.parametrize("name", list(BAD_POSES))
def test_bad_node_poses_are_rejected(name):
    with pytest.raises(GraphError, match="pose"):
        PoseGraph().add_node(0, BAD_POSES[name])


@pytest.fixture
def two_nodes() -> PoseGraph:
    g = PoseGraph()
    g.add_node(0, np.eye(4))
    g.add_node(1, np.eye(4))
    return g


@pytest.mark.parametrize("conf", [np.nan, np.inf, -1.0, 0.0, "high"])
def test_bad_confidences_are_rejected(two_nodes, conf):
    with pytest.raises(GraphError, match="conf"):
        two_nodes.add_pose_edge(0, 1, np.eye(4), conf)
    with pytest.raises(GraphError, match="conf"):
        two_nodes.add_scale_edge(0, 1, 1.0, conf)


@pytest.mark.parametrize("scale", [np.nan, np.inf, 0.0, -2.0])
def test_bad_scale_measurements_are_rejected(two_nodes, scale):
    with pytest.raises(GraphError, match="scale"):
        two_nodes.add_scale_edge(0, 1, scale, 1.0)


def test_bad_pose_measurements_are_rejected(two_nodes):
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(GraphError, match="NaN"):
        two_nodes.add_pose_edge(0, 1, nan, 1.0)
    scaled = np.diag([2.0, 2.0, 2.0, 1.0])
    with pytest.raises(GraphError, match="rigid"):
        two_nodes.add_pose_edge(0, 1, scaled, 1.0)


def test_bad_node_ids_are_rejected(two_nodes):
    with pytest.raises(GraphError, match="not a node"):
        two_nodes.add_pose_edge(0, 7, np.eye(4), 1.0)
    with pytest.raises(GraphError, match="itself"):
        two_nodes.add_pose_edge(1, 1, np.eye(4), 1.0)
    with pytest.raises(GraphError, match="integer"):
        two_nodes.add_scale_edge(0.0, 1, 1.0, 1.0)
    with pytest.raises(GraphError, match="not a node"):
        two_nodes.pose(-1)
    with pytest.raises(GraphError, match="view"):
        two_nodes.add_node(-3, np.eye(4))
    with pytest.raises(GraphError, match="free"):
        two_nodes.optimize(free=[0, 9])


def test_bad_optimizer_settings_are_rejected(two_nodes):
    with pytest.raises(ConfigError, match="unknown optimize option"):
        two_nodes.optimize(max_iterations=3)
    with pytest.raises(ConfigError, match="max_iters"):
        LMParams(max_iters=-1)
    with pytest.raises(ConfigError, match="linear_solver"):
        LMParams(linear_solver="qr")
    with pytest.raises(ConfigError, match="robust kernel"):
        RobustKernel("tukey")
    with pytest.raises(ConfigError, match="threshold"):
        RobustKernel("huber", k=np.nan)


def test_every_input_error_is_a_vista_edge_error():
    assert issubclass(GraphError, VistaEdgeError) and issubclass(ConfigError, VistaEdgeError)


def test_robust_kernels_are_quadratic_near_zero_and_grow_slower_beyond_k():
    s = np.array([0.0, 1e-6, 0.25, 100.0])
    for kind in ("huber", "cauchy"):
        kernel = RobustKernel(kind, k=0.5)
        rho = kernel.rho(s)
        assert rho[0] == 0.0 and rho[1] == pytest.approx(1e-6, rel=1e-5)
        assert rho[3] < 0.5 * s[3]
        h = 1e-7
        np.testing.assert_allclose(
            kernel.weight(s[1:]), (kernel.rho(s[1:] + h) - kernel.rho(s[1:] - h)) / (2 * h), rtol=1e-5
        )
    assert np.array_equal(RobustKernel().rho(s), s)


def test_matrix_free_gradient_equals_jacobian_transpose_times_weighted_residual():
    rng = np.random.default_rng(3)
    poses = np.stack([random_similarity(rng) for _ in range(6)])
    edges = factors.EdgeSet(
        np.array([0, 1, 2, 3]),
        np.array([1, 2, 4, 5]),
        np.stack([random_similarity(rng) for _ in range(4)]),
        rng.uniform(0.5, 3.0, (4, 7)),
        np.zeros(4, dtype=bool),
    )
    r, jacobian_b = factors.residuals_and_jacobians(poses, edges)
    weighted = edges.weight * r
    b_inv = sim3.inverse(poses[edges.b])
    np.testing.assert_allclose(
        factors.gradients_b(r, weighted, b_inv), np.einsum("eji,ej->ei", jacobian_b, weighted), atol=1e-10
    )
