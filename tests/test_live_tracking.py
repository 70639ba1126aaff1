"""Local-map tracking on rendered room frames with exact ground truth: accuracy, hand-over, Sim(3) corrections."""

from __future__ import annotations

import numpy as np
import pytest
from oracle_frontend import EDGE_TRIM, render_sequence

from runtime.live.anchor import KeyframeAnchor, transform_pose
from runtime.live.tracking import FrameTracker
from vista_edge.geometry import so3
from vista_edge.preprocess import crop_resize, grey

# Every test here reads the full 600-frame loop2 render: ~2 min on a cold scene cache, so not in the quick run.
pytestmark = pytest.mark.slow

FRAME_NS = 33_333_333


@pytest.fixture(scope="module")
def scene():
    from oracle import OracleFrontend

    folder = render_sequence("loop2")
    oracle = OracleFrontend(str(folder), seed=0, edge=EDGE_TRIM)
    greys = [grey(crop_resize(oracle.seq.rgb(k))) for k in range(60)]
    return oracle, greys


def anchor_at(scene, k: int, scale: float = 1.0) -> KeyframeAnchor:
    """Keyframe k with exact depth divided by `scale` and a Sim(3) pose that scales it back."""
    oracle, greys = scene
    out = oracle(k, k + 1)
    pose = oracle.seq.pose(k).copy()
    pose[:3, :3] *= scale
    return KeyframeAnchor(
        keyframe_id=k,
        grey=greys[k],
        depth=(out["gt"]["depth_i"] / scale).astype(np.float32),
        conf=out["conf_i"],
        K=out["K"],
        world_T_cam=pose,
        capture_ns=k * FRAME_NS,
    )


def errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    rotation = np.degrees(np.linalg.norm(so3.log(estimate[:3, :3].T @ truth[:3, :3])))
    return float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])), float(rotation)


def started(scene, k: int = 0, scale: float = 1.0) -> FrameTracker:
    """A tracker that saw frame k and then got keyframe k: its tracks lifted with k's depth."""
    tracker = FrameTracker()
    assert tracker.track(scene[1][k], k * FRAME_NS).lost  # no keyframe yet: 2D tracks only
    tracker.add_anchor(anchor_at(scene, k, scale))
    assert tracker.hand_over(k, scene[1][k]) is not None
    return tracker


def test_every_frame_gets_an_accurate_pose_beyond_the_keyframe_view(scene):
    """45 frames (1.5 s, ~50 deg of turn: the first keyframe leaves the view) on one keyframe."""
    oracle, greys = scene
    tracker = started(scene)
    for k in range(1, 45):
        result = tracker.track(greys[k], k * FRAME_NS)
        assert not result.lost, f"lost at frame {k}"
        position_m, rotation_deg = errors(result.world_T_cam, oracle.seq.pose(k))
        assert position_m < 0.15 and rotation_deg < 3.0, (k, position_m, rotation_deg)
    assert tracker.overlap(0) < 0.2  # the keyframe's corners are out of view: triangulated points carry it


def test_a_late_keyframe_leads_with_the_tracks_seen_in_its_frame(scene):
    oracle, greys = scene
    tracker = started(scene)
    for k in range(1, 30):
        assert not tracker.track(greys[k], k * FRAME_NS).lost
    tracker.add_anchor(anchor_at(scene, 12))  # captured at frame 12, arriving at frame 29
    switched = tracker.hand_over(12, greys[29])
    assert switched is not None and switched.anchored >= 20 and tracker.newest == 12
    position_m, rotation_deg = errors(switched.world_T_cam, oracle.seq.pose(29))
    assert position_m < 0.05 and rotation_deg < 1.5


def test_a_sim3_correction_with_scale_moves_the_points_and_the_pose(scene):
    """A pose-graph result that rescales the keyframe by 2 doubles the tracked positions about it."""
    oracle, greys = scene
    tracker = started(scene, scale=0.5)
    before = tracker.track(greys[1], FRAME_NS).world_T_cam
    correction = np.diag([2.0, 2.0, 2.0, 1.0])
    moved = correction @ tracker.poses[0]
    assert np.allclose(tracker.update_poses({0: moved}), correction)
    after = tracker.track(greys[2], 2 * FRAME_NS).world_T_cam
    expected = transform_pose(correction, oracle.seq.pose(2))
    position_m, rotation_deg = errors(after, expected)
    assert position_m < 0.03 and rotation_deg < 1.0
    assert np.linalg.norm(after[:3, 3]) > 1.5 * np.linalg.norm(before[:3, 3]) > 0


def test_an_unrelated_image_is_a_reported_loss(scene):
    tracker = started(scene)
    noise = np.random.default_rng(0).integers(0, 255, (224, 224), dtype=np.uint8)
    result = tracker.track(noise, FRAME_NS)
    assert result.lost and result.quality == -1 and result.world_T_cam is None


def test_relocalisation_finds_a_keyframe_after_a_loss(scene):
    oracle, greys = scene
    tracker = FrameTracker()
    tracker.add_anchor(anchor_at(scene, 0))
    result = tracker.relocalise(greys[6], 6 * FRAME_NS)
    assert not result.lost
    position_m, rotation_deg = errors(result.world_T_cam, oracle.seq.pose(6))
    assert position_m < 0.1 and rotation_deg < 2.0


def test_a_keyframe_arriving_while_lost_brings_tracking_back(scene):
    """No pose for 18 frames (no keyframe yet): keyframe 0 arrives and lifts the tracks alive since."""
    oracle, greys = scene
    tracker = FrameTracker()
    for k in range(18):
        assert tracker.track(greys[k], k * FRAME_NS).lost
    tracker.add_anchor(anchor_at(scene, 0))
    result = tracker.hand_over(0, greys[17])
    assert result is not None and result.anchored >= 20
    position_m, rotation_deg = errors(result.world_T_cam, oracle.seq.pose(17))
    assert position_m < 0.05 and rotation_deg < 1.5


def test_no_keyframe_yet_is_lost():
    result = FrameTracker().track(np.zeros((224, 224), np.uint8), 0)
    assert result.lost and result.keyframe_id == -1
