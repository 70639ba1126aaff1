"""Pose stream: continuity, blended corrections, reset_counter, losses, velocity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from runtime.live.frames import rigid
from runtime.live.pose_stream import LOST_POSITION_VAR, PoseStream, StreamParams
from runtime.live.tracking import TrackResult

FRAME_NS = 33_333_333
GOOD = TrackResult(3, np.eye(4), 200, 180, 90, 0.5, 2.0, 5.0, 250.0)
LOST = TrackResult(3, None, 10, 0, -1, float("nan"), float("nan"), float("nan"), float("nan"))


def moving(k: int, speed: float = 1.0) -> np.ndarray:
    """Flying forward (x) at `speed` m/s, yawing slowly."""
    t = k * FRAME_NS * 1e-9
    return rigid(Rotation.from_euler("z", 0.1 * t).as_matrix(), np.array([speed * t, 0.0, -1.0]))


def feed(stream: PoseStream, k: int, pose, **kwargs):
    return stream.update(
        pose, GOOD if pose is not None else LOST, capture_ns=k * FRAME_NS, seq=k, metric_scale=1.0, **kwargs
    )


def test_constant_motion_gives_body_velocity_and_no_resets():
    stream = PoseStream()
    samples = [feed(stream, k, moving(k)) for k in range(30)]
    last = samples[-1]
    np.testing.assert_allclose(last.position_local, moving(29)[:3, 3], atol=1e-9)
    assert last.velocity_body[0] == pytest.approx(1.0, abs=0.01)
    assert last.angular_velocity_body[2] == pytest.approx(0.1, abs=0.01)
    assert {s.reset_counter for s in samples} == {0}
    assert last.quality == 90 and not last.lost


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-2.0, 2.0))
def test_small_correction_is_blended_without_a_jump(dx, dy, dyaw_deg):
    stream = PoseStream()
    for k in range(10):
        before = feed(stream, k, moving(k))
    correction = rigid(Rotation.from_euler("z", dyaw_deg, degrees=True).as_matrix(), np.array([dx, dy, 0.0]))
    at = feed(stream, 10, correction @ moving(10), discontinuity=True)
    step = np.linalg.norm(at.position_local - before.position_local)
    # the frame-to-frame step stays the motion's (up to the constant-velocity prediction), not the correction
    assert step == pytest.approx(np.linalg.norm(moving(10)[:3, 3] - moving(9)[:3, 3]), abs=2e-4)
    assert at.reset_counter == 0
    for k in range(11, 11 + 90):  # 3 s = 6 blend time constants
        last = feed(stream, k, correction @ moving(k))
    np.testing.assert_allclose(last.position_local, (correction @ moving(100))[:3, 3], atol=0.01)


@pytest.mark.parametrize(
    "jump",
    [
        rigid(np.eye(3), np.array([1.0, 0, 0])),
        rigid(Rotation.from_euler("z", 30, degrees=True).as_matrix(), np.zeros(3)),
    ],
)
def test_large_correction_increments_reset_counter_and_jumps(jump):
    stream = PoseStream()
    for k in range(10):
        feed(stream, k, moving(k))
    after = feed(stream, 10, jump @ moving(10), discontinuity=True)
    assert after.reset_counter == 1
    np.testing.assert_allclose(after.position_local, (jump @ moving(10))[:3, 3], atol=1e-9)


def test_forced_reset_and_wrap_at_256():
    stream = PoseStream()
    feed(stream, 0, moving(0))
    for k in range(1, 258):
        sample = feed(stream, k, moving(k), force_reset=True)
    assert sample.reset_counter == 257 % 256
    assert stream.resets == 257


def test_loss_is_reported_with_the_last_pose_then_a_long_loss_relocalises():
    stream = PoseStream(StreamParams(max_gap_s=0.3))
    for k in range(5):
        good = feed(stream, k, moving(k))
    lost = [feed(stream, k, None) for k in range(5, 20)]  # 0.5 s
    assert all(s.quality == -1 and s.lost for s in lost)
    np.testing.assert_allclose(lost[-1].position_local, good.position_local)
    assert lost[0].pose_covariance[0, 0] == LOST_POSITION_VAR
    back = feed(stream, 20, moving(20))
    assert back.reset_counter == 1 and back.quality == 90


def test_short_loss_recovery_is_blended():
    stream = PoseStream()
    for k in range(5):
        feed(stream, k, moving(k))
    feed(stream, 5, None)
    assert feed(stream, 6, moving(6)).reset_counter == 0


def test_before_any_pose_the_stream_reports_lost_at_the_origin():
    sample = feed(PoseStream(), 0, None)
    assert sample.lost and np.all(sample.position_local == 0) and sample.quat_wxyz_local_body[0] == 1.0


@pytest.mark.parametrize(("depth_m", "resets"), [(2.0, 0), (0.5, 1)])
def test_the_blend_limit_grows_with_the_scene_depth(depth_m, resets):
    track = TrackResult(3, np.eye(4), 200, 180, 90, 0.5, depth_m, 5.0, 250.0)
    stream = PoseStream()
    for k in range(10):
        stream.update(moving(k), track, capture_ns=k * FRAME_NS, seq=k, metric_scale=1.0)
    jump = rigid(np.eye(3), np.array([0.18, 0.0, 0.0]))  # 9 % of 2 m, 36 % of 0.5 m
    after = stream.update(
        jump @ moving(10), track, capture_ns=10 * FRAME_NS, seq=10, metric_scale=1.0, discontinuity=True
    )
    assert after.reset_counter == resets
