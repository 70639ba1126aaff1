"""Graph construction of `Slam` with an exact synthetic frontend (no backend: `pgo: false`).

Frame k is a constant grey image of value k, so `encode()` reads the frame index back from
a pixel. The frontend answers with the exact relative pose of a known trajectory, a planar
pointmap, and a per-pass scale (like the network); non-adjacent passes get a low pose
confidence when `weak_gap` says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vista_edge.frontend import EncodedView, PairResult
from vista_edge.intrinsics import estimate_shared_intrinsics
from vista_edge.mapping import depth_scale, split_sim3
from vista_edge.slam import Slam


@dataclass(frozen=True)
class IndexView(EncodedView):
    index: int = -1


def gt_poses(count: int) -> np.ndarray:
    """world_T_cam of frame k: moving along x, yawing slowly."""
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("y", np.linspace(0, 0.6, count)[:, None]).as_matrix()
    poses[:, 0, 3] = 0.1 * np.arange(count)
    return poses


class ExactFrontend:
    def __init__(self, count: int, *, weak_gap: int | None = None, seed: int = 0) -> None:
        self.world_T_cam = gt_poses(count)
        self.weak_gap = weak_gap
        self.rng = np.random.default_rng(seed)
        self.calls: list[tuple[int, int, float | None]] = []
        v, u = np.mgrid[0:224, 0:224].astype(np.float32)
        depth = 2.0 + 0.002 * u
        self.pts = np.stack([(u - 112) / 200 * depth, (v - 112) / 200 * depth, depth], -1).astype(np.float32)
        self.conf = (1.5 + (u + v) / 100).astype(np.float32)

    def encode(self, image_rgb_u8: np.ndarray) -> IndexView:
        return IndexView(tokens=np.zeros((1, 196, 4), np.float32), index=int(image_rgb_u8[0, 0, 0]))

    def associate(self, view_i: IndexView, view_j: IndexView, *, min_pose_conf: float | None = None) -> PairResult:
        i, j = view_i.index, view_j.index
        self.calls.append((i, j, min_pose_conf))
        scale = float(np.exp(self.rng.normal(0, 0.2)))
        pose = np.linalg.inv(self.world_T_cam[j]) @ self.world_T_cam[i]
        pose[:3, 3] *= scale
        conf = 0.4 if self.weak_gap is not None and abs(i - j) >= self.weak_gap else 0.95
        result = {"pose_ij": pose.astype(np.float32), "conf_ij": conf, "pose_ji": np.linalg.inv(pose), "conf_ji": conf}
        if min_pose_conf is None or conf >= min_pose_conf:
            pts = self.pts * scale
            result.update(pts3d_i=pts, conf_i=self.conf, pts3d_j=pts, conf_j=self.conf)
        return PairResult(**result)


def frames(count: int):
    for k in range(count):
        yield np.full((60, 80, 3), k, np.uint8), 10.0 + k / 30


def run(frontend: ExactFrontend, count: int, **overrides) -> Slam:
    config = {"keyframe_detection": "stride", "stride": 1, "pgo": False, "loop_closure": False, **overrides}
    slam = Slam(frontend, config, total_frames=count)
    for rgb, stamp in frames(count):
        slam.step(rgb, stamp)
    slam.finish()
    return slam


def test_neighbour_passes_run_ascending_and_only_non_adjacent_ones_may_be_skipped() -> None:
    frontend = ExactFrontend(8)
    run(frontend, 8, neighbor_edge_num=3)
    # stride keyframes are frames 1..7 -> views 0..6; view 4 is frame 5: passes with frames 2, 3, 4.
    assert [(i, j) for i, j, _ in frontend.calls if i == 5] == [(5, 2), (5, 3), (5, 4)]
    assert all((threshold is None) == (i - j == 1) for i, j, threshold in frontend.calls)
    assert {t for *_, t in frontend.calls if t is not None} == {0.75}


def test_rejected_passes_add_no_nodes() -> None:
    frontend = ExactFrontend(9, weak_gap=3)
    slam = run(frontend, 9, neighbor_edge_num=3)
    stats = slam.stats()
    assert stats.keyframes == 8
    assert stats.passes_rejected == 5  # (3,0) (4,1) … (7,4) in view ids
    # every view i >= 2 has nodes from passes (i, i-2), (i, i-1), (i+1, i), (i+2, i) where they exist
    assert [len(slam.graph.views[v].nodes) for v in range(8)] == [2, 3, 4, 4, 4, 4, 3, 2]


def test_view_graph_lists_partner_views() -> None:
    slam = run(ExactFrontend(5), 5, neighbor_edge_num=2)
    assert slam.view_graph() == {0: [1, 2], 1: [0, 2, 3], 2: [0, 1, 3], 3: [1, 2]}


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), neighbours=st.integers(1, 4))
def test_chained_poses_recover_the_trajectory_up_to_one_scale(seed: int, neighbours: int) -> None:
    count = 12
    frontend = ExactFrontend(count, seed=seed)
    slam = run(frontend, count, neighbor_edge_num=neighbours)
    timestamps, poses = slam.trajectory()
    truth = np.linalg.inv(frontend.world_T_cam[1]) @ frontend.world_T_cam[1:]
    assert np.allclose(timestamps, 10.0 + np.arange(1, count) / 30)
    assert np.allclose(poses[:, :3, :3], truth[:, :3, :3], atol=1e-5)
    # one global scale: the first pass's network scale
    ratio = np.linalg.norm(poses[1:, :3, 3], axis=1) / np.linalg.norm(truth[1:, :3, 3], axis=1)
    assert np.allclose(ratio, ratio[0], rtol=1e-4)


def test_keyframe_exposes_best_node_maps_and_pose() -> None:
    slam = run(ExactFrontend(6), 6)
    keyframe = slam.keyframe(2)
    assert keyframe.frame_index == 3 and keyframe.image_rgb.shape == (224, 224, 3) and keyframe.grey.shape == (224, 224)
    assert keyframe.depth.shape == (224, 224) and keyframe.K.shape == (3, 3)
    points = keyframe.pointmap_cam()
    assert np.allclose(points[..., 2], keyframe.depth * keyframe.scale)
    assert np.allclose(keyframe.world_T_cam, slam.trajectory()[1][2])


def test_step_result_reports_keyframes_and_pose() -> None:
    frontend = ExactFrontend(4)
    slam = Slam(frontend, {"keyframe_detection": "stride", "stride": 2, "pgo": False, "loop_closure": False})
    results = [slam.step(rgb, t) for rgb, t in frames(4)]
    assert [r.is_keyframe for r in results] == [False, True, False, True]
    assert [r.view_id for r in results] == [None, 0, None, 1]
    assert results[0].world_T_cam is None and np.allclose(results[1].world_T_cam, np.eye(4))


def test_max_view_num_stops_plain_stride_and_asks_flow_stride_to_restart() -> None:
    capped = run(ExactFrontend(10), 10, max_view_num=4)
    assert capped.stats().keyframes == 4  # known length: stride capped to 4 evenly spaced frames
    streaming = Slam(
        ExactFrontend(10),
        {"keyframe_detection": "stride", "stride": 1, "max_view_num": 4, "pgo": False, "loop_closure": False},
    )
    results = [streaming.step(rgb, t) for rgb, t in frames(10)]
    # unknown length: the official stops after the keyframe that exceeds the limit
    assert streaming.stats().keyframes == 5 and results[5].stopped and results[-1].stopped
    flow = Slam(
        ExactFrontend(10), {"keyframe_detection": "flow_stride", "max_view_num": 2, "pgo": False, "loop_closure": False}
    )
    results = [flow.step(rgb, t) for rgb, t in frames(4)]
    # constant images have no corners: every frame is a flow keyframe
    assert results[2].needs_stride_restart


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), ratio=st.floats(0.05, 20.0))
def test_depth_scale_is_the_weighted_least_squares_ratio(seed: int, ratio: float) -> None:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1, 3, (224, 224)).astype(np.float32)
    conf_n = rng.uniform(1, 5, (224, 224)).astype(np.float32)
    conf_f = rng.uniform(1, 5, (224, 224)).astype(np.float32)
    noisy = (ratio * depth * rng.uniform(0.9, 1.1, depth.shape)).astype(np.float32)
    scale, conf = depth_scale(depth, conf_n, noisy, conf_f)
    w = np.maximum(conf_n.astype(np.float64) * conf_f, 1e-6)
    expected = np.sum(w * depth * noisy) / np.sum(w * depth * depth)
    assert scale == pytest.approx(expected, rel=1e-5)
    assert conf == pytest.approx(np.mean(np.sqrt(conf_n.astype(np.float64) * conf_f)), rel=1e-5)


def test_depth_scale_floors_tiny_weights() -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(1, 3, (224, 224)).astype(np.float32)
    conf_n = rng.uniform(0, 1e-5, (224, 224)).astype(np.float32)  # most c_n c_f under the 1e-6 floor
    conf_f = rng.uniform(0, 1, (224, 224)).astype(np.float32)
    noisy = (depth * rng.uniform(0.5, 1.5, depth.shape)).astype(np.float32)
    scale, conf = depth_scale(depth, conf_n, noisy, conf_f)
    w = np.maximum(conf_n.astype(np.float64) * conf_f, 1e-6)
    assert scale == pytest.approx(np.sum(w * depth * noisy) / np.sum(w * depth * depth), rel=1e-5)
    assert conf == pytest.approx(np.mean(np.sqrt(conf_n.astype(np.float64) * conf_f)), rel=1e-5)


def test_split_sim3_drops_the_scale() -> None:
    sim3 = np.eye(4)
    sim3[:3, :3] = 3.0 * Rotation.from_euler("z", 0.3).as_matrix()
    sim3[:3, 3] = [1, 2, 3]
    pose, scale = split_sim3(sim3)
    assert scale == pytest.approx(3.0) and np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3))


def test_flow_stride_reruns_the_sequence_in_stride_mode() -> None:
    from vista_edge.sequence import SequenceRun

    config = {"keyframe_detection": "flow_stride", "max_view_num": 4, "stride": 3, "pgo": False, "loop_closure": False}
    run_ = SequenceRun(ExactFrontend(10), config, lambda: frames(10), total_frames=10)
    slam = run_.run()
    assert run_.restarted_in_stride and slam.config.keyframe_detection == "stride"
    assert [slam.keyframe(v).frame_index for v in range(slam.keyframe_count)] == [1, 4, 7]
    assert slam.stats().frames == 10


class VaryingFrontend(ExactFrontend):
    """Each pass has its own focal length and confidence level, so best nodes change as views gain nodes."""

    def __init__(self, count: int) -> None:
        super().__init__(count)
        self.passes: dict[tuple[int, int], PairResult] = {}

    def associate(self, view_i: IndexView, view_j: IndexView, *, min_pose_conf: float | None = None) -> PairResult:
        pair = super().associate(view_i, view_j, min_pose_conf=min_pose_conf)
        i, j = view_i.index, view_j.index
        focal = 1.0 + 0.05 * ((3 * i + j) % 7)
        level = 1.0 + 0.1 * ((5 * i + 2 * j) % 11)
        pts = pair.pts3d_i * np.array([focal, focal, 1.0], np.float32)
        poses = (pair.pose_ij, pair.conf_ij, pair.pose_ji, pair.conf_ji)
        varied = PairResult(*poses, pts, self.conf * level, pts, self.conf)
        self.passes[(i, j)] = varied
        return varied


def test_best_node_K_is_its_pass_K_and_superseded_best_nodes_are_never_estimated(monkeypatch) -> None:
    import vista_edge.slam.passes as slam_module

    estimates: list[int] = []

    def counting(*maps: np.ndarray) -> np.ndarray:
        estimates.append(1)
        return estimate_shared_intrinsics(*maps)

    monkeypatch.setattr(slam_module, "estimate_shared_intrinsics", counting)
    count = 14
    frontend = VaryingFrontend(count)
    slam = run(frontend, count, neighbor_edge_num=3)
    final_best_passes = set()
    for view in range(slam.keyframe_count):
        record = slam.graph.views[view]
        position = record.nodes.index(record.best_node)
        partner = record.partners[position]
        # frame = view + 1 (stride 1 skips frame 0); a pass is keyed (later frame, earlier frame)
        frame, partner_frame = view + 1, partner + 1
        key = (max(frame, partner_frame), min(frame, partner_frame))
        final_best_passes.add(key)
        pair = frontend.passes[key]
        expected = estimate_shared_intrinsics(pair.pts3d_i, pair.conf_i, pair.pts3d_j, pair.conf_j)
        assert np.array_equal(slam.keyframe(view).K, expected)
    assert any(record.best_node != record.nodes[0] for record in slam.graph.views)  # best nodes did change
    assert len(estimates) == len(final_best_passes)  # one estimate per final best pass, none for superseded ones
