"""The robust graph in the pipeline: wrong passes left out or down-weighted and counted; `robust: false` official."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_slam_graph import ExactFrontend, IndexView, frames, gt_poses
from test_slam_pgo import FixedLoops, RecordingGraph

from vista_edge.frontend import PairResult
from vista_edge.slam import Slam

COUNT = 40


class WrongPasses(ExactFrontend):
    """Passes with a network's noise (0.3 deg, 3 mm), except the listed (frame i, frame j) ones:
    a confident pose 40 degrees and 0.5 m off."""

    def __init__(self, count: int, wrong: set[tuple[int, int]]) -> None:
        super().__init__(count)
        self.wrong = wrong
        self.noise = np.random.default_rng(7)

    def associate(self, view_i: IndexView, view_j: IndexView, *, min_pose_conf: float | None = None) -> PairResult:
        result = super().associate(view_i, view_j, min_pose_conf=min_pose_conf)
        off = np.eye(4)
        if (view_i.index, view_j.index) in self.wrong:
            off[:3, :3] = Rotation.from_euler("z", 40, degrees=True).as_matrix()
            off[:3, 3] = (0.5, -0.3, 0.2)
        else:
            off[:3, :3] = Rotation.from_rotvec(self.noise.normal(0, np.deg2rad(0.3) / np.sqrt(3), 3)).as_matrix()
            off[:3, 3] = self.noise.normal(0, 0.003, 3)
        pose = (result.pose_ij.astype(np.float64) @ off).astype(np.float32)
        return dataclasses.replace(result, pose_ij=pose, pose_ji=np.linalg.inv(pose), conf_ij=0.8)


def _run(frontend: ExactFrontend, loops: dict[int, list[int]] | None = None, **overrides) -> Slam:
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, **overrides}
    slam = Slam(frontend, config, total_frames=COUNT)
    if loops:
        slam.loop_detector = FixedLoops(loops)
    for rgb, stamp in frames(COUNT):
        slam.step(rgb, stamp)
    slam.finish()
    return slam


def _error(slam: Slam) -> float:
    """Largest rotation error (deg) of the keyframes relative to keyframe 0, against the truth."""
    _, poses = slam.trajectory()
    truth = gt_poses(COUNT)[1:]  # view v is frame v + 1 (stride keyframing never takes frame 0)
    relative = np.linalg.inv(poses[0]) @ poses
    relative_truth = np.linalg.inv(truth[0]) @ truth[: len(poses)]
    angles = Rotation.from_matrix(relative[:, :3, :3] @ np.swapaxes(relative_truth[:, :3, :3], 1, 2)).magnitude()
    return float(np.degrees(angles.max()))


def test_a_wrong_neighbour_pass_is_left_out_and_counted() -> None:
    wrong = {(21, 19)}  # view 20's pass with view 18
    robust = _run(WrongPasses(COUNT, wrong))
    official = _run(WrongPasses(COUNT, wrong), robust=False)
    assert (20, 18, 0.0) in robust.pass_outcomes()
    summary = robust.robust_summary()
    assert summary["enabled"] and summary["inconsistent_neighbour_passes"] == 1
    assert summary["inconsistent_loops"] == 0 and summary["pgo_rejected_passes"] == 0
    assert official.robust_summary() == {
        "enabled": False,
        "inconsistent_neighbour_passes": 0,
        "inconsistent_loops": 0,
        "pgo_downweighted_passes": 0,
        "pgo_rejected_passes": 0,
    }
    clean = _run(WrongPasses(COUNT, set()))
    assert _error(robust) < 1.05 * _error(clean) and _error(official) > 5 * _error(clean)


def test_a_wrong_loop_waits_for_a_partner_and_is_left_out_while_right_loops_enter() -> None:
    loops = {30: [5], 31: [6], 32: [7], 35: [2]}
    slam = _run(WrongPasses(COUNT, {(36, 3)}), loops=loops)
    summary = slam.robust_summary()
    assert slam.stats().loops_accepted == 3 and summary["inconsistent_loops"] == 1
    assert (35, 2, 0.0) in slam.pass_outcomes()
    assert sorted(slam.loop_edges()) == [(30, 5), (31, 6), (32, 7)]


def test_a_wrong_pass_that_no_check_can_place_is_down_weighted_by_the_pgo() -> None:
    """Two-pass views cannot vote: the PGO's outlier weights catch the wrong one (and count it)."""
    wrong = {(21, 19)}
    slam = _run(WrongPasses(COUNT, wrong), neighbor_edge_num=2)
    weight = {(i, j): w for i, j, w in slam.pass_outcomes()}[(20, 18)]
    summary = slam.robust_summary()
    assert weight < 0.1 and summary["pgo_rejected_passes"] >= 1 and summary["inconsistent_neighbour_passes"] == 0
    assert summary["pgo_downweighted_passes"] >= summary["pgo_rejected_passes"]
    clean = _run(WrongPasses(COUNT, set()), neighbor_edge_num=2)
    assert _error(slam) < 1.05 * _error(clean)


@pytest.mark.parametrize("robust", [True, False])
def test_robust_false_optimises_the_official_cost_and_checks_nothing(monkeypatch, robust: bool) -> None:
    calls: list[dict] = []

    class Recording(RecordingGraph):
        def optimize(self, free=None, params=None, **overrides):
            calls.append(overrides)
            return super().optimize(free, params, **overrides)

    monkeypatch.setattr(Slam, "_make_backend", staticmethod(Recording))
    slam = _run(ExactFrontend(COUNT), pgo_every=10, robust=robust)
    assert calls and all(("outliers" in overrides) == robust for overrides in calls)
    assert (slam.passes.loop_gate is not None) == robust


def test_summary_json_carries_the_robust_counts() -> None:
    from runtime.keyframes.run_summary import run_summary

    slam = _run(WrongPasses(COUNT, {(21, 19)}))
    summary = run_summary(slam, 1.0, False, False, None)
    assert summary["robust"]["inconsistent_neighbour_passes"] == 1 and summary["config"]["robust"] is True


def test_odometry_enters_as_a_trusted_relative_edge_between_first_nodes() -> None:
    slam = _run(WrongPasses(COUNT, set()))
    graph = slam.graph
    first = [graph.views[v].nodes[0] for v in (5, 4)]
    truth = np.linalg.inv(graph.node_poses[first[1]]) @ graph.node_poses[first[0]]  # N_4⁻¹ N_5, current estimate
    edge = graph.add_relative_edge(5, 4, truth, np.eye(6) * 50.0, scale_information=10.0)
    assert edge is not None and graph.backend.edges().kind[edge] == 0  # EdgeKind.TRUSTED
    before = graph.edge_count
    slam.pgo.run(None)
    assert graph.backend.outlier_weights()[edge] == 1.0 and graph.edge_count == before
    no_backend = _run(WrongPasses(COUNT, set()), pgo=False)
    assert no_backend.graph.add_relative_edge(5, 4, truth, np.eye(7)) is None
