"""Data-driven outlier weighting: the scale estimate, the weights, IRLS on graphs, relative edges with Ω."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from vista_edge.errors import ConfigError, GraphError
from vista_edge.evaluation import umeyama
from vista_edge.geometry import sim3
from vista_edge.posegraph import EdgeKind, OutlierModel, PoseGraph
from vista_edge.posegraph.outliers import block_scales, normalized_costs, robust_weights
from vista_edge.posegraph.synthetic import GraphNoise, make_graph

SIGMAS = np.array([0.02, 0.02, 0.02, 0.01, 0.01, 0.01, 0.005])  # rho, phi, sigma blocks


def _residuals(rng: np.random.Generator, count: int) -> np.ndarray:
    return rng.standard_normal((count, 7)) * SIGMAS


@pytest.mark.parametrize("outlier_share", [0.0, 0.2])
def test_block_scales_recover_each_blocks_spread_despite_outliers(outlier_share: float) -> None:
    rng = np.random.default_rng(0)
    z = _residuals(rng, 4000)
    wrong = rng.random(len(z)) < outlier_share
    z[wrong] = rng.standard_normal((wrong.sum(), 7)) * 2.0  # 100-400x the inlier spread
    scales = np.sqrt(block_scales(z))
    # the median is biased by a share ε of outliers by about ε/(1-ε) of a quantile: 20 % -> within ~35 %
    tolerance = 0.1 if outlier_share == 0 else 0.35
    np.testing.assert_allclose(scales, SIGMAS[[0, 3, 6]], rtol=tolerance)


def test_normalised_costs_of_inliers_follow_chi2_7_whatever_the_units() -> None:
    rng = np.random.default_rng(1)
    r = _residuals(rng, 5000)
    weight = np.full((len(r), 7), 0.8)
    kind = np.full(len(r), EdgeKind.NEIGHBOUR, dtype=np.int8)
    costs = normalized_costs(r, weight, kind, min_class_edges=12)
    assert abs(np.mean(costs) - 7.0) < 0.3
    # the same residuals in other units (x 1000) give the same normalised costs
    np.testing.assert_allclose(normalized_costs(1000 * r, weight, kind, 12), costs, rtol=1e-9)
    assert np.mean(costs > chi2.ppf(0.999, 7)) < 0.003


def test_loops_get_their_own_scale_but_never_below_the_neighbours() -> None:
    rng = np.random.default_rng(2)
    r = np.concatenate([_residuals(rng, 300), 3.0 * _residuals(rng, 40), 0.1 * _residuals(rng, 40)])
    kind = np.array([EdgeKind.NEIGHBOUR] * 300 + [EdgeKind.LOOP] * 40 + [EdgeKind.NEIGHBOUR] * 0, dtype=np.int8)
    kind = np.concatenate([kind, np.full(40, EdgeKind.TRUSTED, dtype=np.int8)])
    costs = normalized_costs(r, np.ones((len(r), 7)), kind, min_class_edges=12)
    assert abs(np.mean(costs[300:340]) - 7.0) < 2.0  # noisier loops are normalised by their own scale
    assert np.all(costs[340:] == 0.0)  # trusted edges are never scored
    precise = np.concatenate([_residuals(rng, 300), 0.2 * _residuals(rng, 40)])
    costs = normalized_costs(precise, np.ones((340, 7)), kind[:340], min_class_edges=12)
    assert np.mean(costs[300:]) < 1.0  # precise loops keep the neighbours' scale, not a tighter one


def test_weights_are_one_inside_the_threshold_and_fall_as_its_ratio_beyond() -> None:
    model = OutlierModel()
    tau2 = chi2.ppf(model.quantile, 7)
    costs = np.array([0.0, 7.0, tau2, 4 * tau2, 1e12, 1e12])
    kind = np.array([1, 1, 2, 2, 1, 0], dtype=np.int8)
    weights = robust_weights(costs, kind, model)
    np.testing.assert_allclose(weights, [1.0, 1.0, 1.0, 0.25, model.min_weight, 1.0])
    with pytest.raises(ConfigError, match="quantile"):
        OutlierModel(quantile=1.5)


def _ate(graph: PoseGraph, synthetic) -> float:
    estimate = graph.poses()[synthetic.view_first_node][:, :3, 3]
    truth = synthetic.view_gt[:, :3, 3]
    aligned = umeyama(estimate, truth, with_scale=True).apply(estimate)
    return float(np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))))


def test_wrong_loops_are_rejected_and_counted_and_a_clean_graph_keeps_its_optimum() -> None:
    dirty = make_graph(150, seed=3, noise=GraphNoise(outlier_fraction=0.08))
    plain, robust = dirty.build(), dirty.build()
    plain.optimize()
    report = robust.optimize(outliers=OutlierModel())
    weights = robust.outlier_weights()
    wrong = dirty.edge_outlier
    assert wrong.sum() >= 2
    assert np.all(weights[wrong] < 0.1)  # every wrong loop rejected ...
    assert np.sum(weights[~wrong] < 0.1) == 0  # ... and no right pass
    assert report.rejected == wrong.sum() and report.robust_rounds >= 1
    assert _ate(robust, dirty) < 0.5 * _ate(plain, dirty)
    clean = make_graph(150, seed=3, noise=GraphNoise(outlier_fraction=0.0))
    plain, robust = clean.build(), clean.build()
    plain.optimize()
    robust.optimize(outliers=OutlierModel())
    assert _ate(robust, clean) <= 1.05 * _ate(plain, clean)
    assert np.all(robust.outlier_weights()[clean.edge_kind == "scale"] == 1.0)


def _two_node_graph() -> tuple[PoseGraph, np.ndarray]:
    graph = PoseGraph()
    truth = sim3.exp(np.array([0.3, -0.1, 0.2, 0.05, 0.1, -0.02, 0.1]))
    graph.add_node(0, np.eye(4))
    graph.add_node(0, truth @ sim3.exp(np.full(7, 0.05)))
    return graph, truth


def test_a_relative_edge_with_diagonal_information_equals_a_pose_edge() -> None:
    rng = np.random.default_rng(4)
    synthetic = make_graph(30, seed=4)
    with_pose, with_relative = synthetic.build(), synthetic.build()
    a, b = int(synthetic.view_first_node[20]), int(synthetic.view_first_node[5])
    truth = np.linalg.inv(synthetic.node_gt[b]) @ synthetic.node_gt[a]
    measured = truth @ sim3.exp(np.concatenate([0.01 * rng.standard_normal(6), [0.0]]))
    rigid = sim3.split(measured)[0]
    with_pose.add_pose_edge(a, b, rigid, conf=0.9)
    with_relative.add_relative_edge(a, b, rigid, np.diag(np.full(6, 0.9)), scale_information=0.9, trusted=False)
    with_pose.optimize(rel_cost_tol=1e-12)
    with_relative.optimize(rel_cost_tol=1e-12)
    np.testing.assert_allclose(with_relative.poses(), with_pose.poses(), atol=1e-8)


def test_a_full_information_edge_pulls_along_its_strong_direction_and_trusted_edges_keep_weight_one() -> None:
    graph, truth = _two_node_graph()
    omega = np.diag([1e4, 1e-2, 1e-2, 1.0, 1.0, 1.0, 1.0])
    rotation = np.linalg.qr(np.random.default_rng(5).standard_normal((3, 3)))[0]
    rotation *= np.sign(np.linalg.det(rotation))
    mix = np.eye(7)
    mix[:3, :3] = rotation
    omega = mix @ omega @ mix.T  # strong along one rotated translation direction: a full (non-diagonal) Ω
    edge = graph.add_relative_edge(1, 0, truth, omega)
    report = graph.optimize(free=[1], outliers=OutlierModel(), rel_cost_tol=1e-14)
    np.testing.assert_allclose(graph.pose(1), truth, atol=1e-6)
    assert report.cost_after < 1e-10 and graph.outlier_weights()[edge] == 1.0
    assert graph.edges().kind[edge] == EdgeKind.TRUSTED


@pytest.mark.parametrize(
    ("information", "scale", "message"),
    [
        (np.eye(6), None, "needs scale_information"),
        (np.eye(7), 1.0, "6x6 information only"),
        (np.eye(5), None, "7x7"),
        (np.triu(np.ones((7, 7))), None, "symmetric"),
        (-np.eye(7), None, "positive definite"),
        (np.full((7, 7), np.nan), None, "NaN"),
    ],
)
def test_bad_information_matrices_are_one_line_errors(information, scale, message) -> None:
    graph, truth = _two_node_graph()
    with pytest.raises(GraphError, match=message):
        graph.add_relative_edge(1, 0, truth, information, scale)
