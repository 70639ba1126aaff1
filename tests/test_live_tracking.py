"""Per-frame LK + PnP tracking on rendered room frames with exact ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from oracle_frontend import EDGE_TRIM, render_sequence

from runtime.live.frames import rigid
from runtime.live.tracking import FrameTracker, KeyframeTarget
from vista_edge.geometry import so3
from vista_edge.preprocess import crop_resize, grey

FRAME_NS = 33_333_333


@pytest.fixture(scope="module")
def scene():
    from oracle import OracleFrontend

    folder = render_sequence("loop2")
    oracle = OracleFrontend(str(folder), seed=0, edge=EDGE_TRIM)
    greys = [grey(crop_resize(oracle.seq.rgb(k))) for k in range(40)]
    return oracle, greys


def target_at(scene, k: int, world_T_cam: np.ndarray | None = None) -> KeyframeTarget:
    oracle, greys = scene
    out = oracle(k, k + 1)
    return KeyframeTarget(
        keyframe_id=k,
        grey=greys[k],
        depth=out["gt"]["depth_i"].astype(np.float32),
        conf=out["conf_i"],
        K=out["K"],
        world_T_cam=oracle.seq.pose(k) if world_T_cam is None else world_T_cam,
        capture_ns=k * FRAME_NS,
    )


def errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    rotation = np.degrees(np.linalg.norm(so3.log(estimate[:3, :3].T @ truth[:3, :3])))
    return float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])), float(rotation)


def test_every_frame_gets_an_accurate_pose(scene):
    oracle, greys = scene
    tracker = FrameTracker()
    tracker.set_keyframe(target_at(scene, 0))
    for k in range(1, 16):
        result = tracker.track(greys[k], k * FRAME_NS)
        assert not result.lost and result.keyframe_id == 0
        metres, degrees = errors(result.world_T_cam, oracle.seq.pose(k))
        assert metres < 0.01 and degrees < 0.3
        assert 1 <= result.quality <= 100 and result.inliers >= 0.9 * result.tracked
        assert result.reprojection_px < 1.0 and result.median_depth > 0.5


def test_dropped_frames_are_bridged_by_the_motion_prediction(scene):
    oracle, greys = scene
    tracker = FrameTracker()
    tracker.set_keyframe(target_at(scene, 0))
    for k in (1, 2, 3, 7, 11, 15):  # a stalled loop: 4-frame gaps (~35 px)
        result = tracker.track(greys[k], k * FRAME_NS)
        assert not result.lost
        metres, degrees = errors(result.world_T_cam, oracle.seq.pose(k))
        assert metres < 0.02 and degrees < 0.5


def test_a_late_keyframe_is_carried_through_the_frames_since(scene):
    oracle, greys = scene
    tracker = FrameTracker()
    tracker.set_keyframe(target_at(scene, 10))
    assert [tracker.advance(g) > 100 for g in greys[11:20]] == [True] * 9
    result = tracker.track(greys[20], 20 * FRAME_NS)
    assert not result.lost and result.keyframe_id == 10
    metres, degrees = errors(result.world_T_cam, oracle.seq.pose(20))
    assert metres < 0.02 and degrees < 0.5


def test_a_pose_graph_correction_moves_the_result_with_the_keyframe(scene):
    oracle, greys = scene
    tracker = FrameTracker()
    tracker.set_keyframe(target_at(scene, 0))
    before = tracker.track(greys[1], FRAME_NS).world_T_cam
    correction = rigid(so3.exp(np.array([0.0, 0.02, 0.0])), np.array([0.05, 0.0, -0.02]))
    tracker.update_keyframe_pose(correction @ oracle.seq.pose(0))
    after = tracker.track(greys[2], 2 * FRAME_NS).world_T_cam
    metres, degrees = errors(after, correction @ oracle.seq.pose(2))
    assert metres < 0.01 and degrees < 0.3
    assert np.linalg.norm(after[:3, 3] - before[:3, 3]) > 0.04


def test_an_unrelated_image_is_a_reported_loss(scene):
    _, greys = scene
    tracker = FrameTracker()
    tracker.set_keyframe(target_at(scene, 0))
    noise = np.random.default_rng(1).integers(0, 256, (224, 224), dtype=np.uint8)
    result = tracker.track(noise, FRAME_NS)
    assert result.lost and result.quality == -1 and result.world_T_cam is None
    assert tracker.track(greys[2], 2 * FRAME_NS).lost  # the tracks are gone: wait for the next keyframe


def test_no_keyframe_yet_is_lost():
    result = FrameTracker().track(np.zeros((224, 224), np.uint8))
    assert result.lost and result.keyframe_id == -1
