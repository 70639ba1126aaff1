"""Pose stream: continuity, blended corrections, reset_counter, losses, velocity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from runtime.stream.pose_stream import LOST_POSITION_VAR, Event, PoseStream, StreamParams, pose_jump
from runtime.tracking.anchor import TrackResult
from vista_edge.geometry.se3 import from_rotation_translation as rigid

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
    at = feed(stream, 10, correction @ moving(10), events=frozenset({Event.KEYFRAME_SWITCH}), reference=moving(10))
    step = np.linalg.norm(at.position_local - before.position_local)
    # the frame-to-frame step stays the motion's, not the correction
    assert step == pytest.approx(np.linalg.norm(moving(10)[:3, 3] - moving(9)[:3, 3]), abs=1e-9)
    assert at.reset_counter == 0
    for k in range(11, 11 + 90):  # 3 s: 0.14 m at 0.25 m/s, then 4 time constants
        last = feed(stream, k, correction @ moving(k))
    np.testing.assert_allclose(last.position_local, (correction @ moving(100))[:3, 3], atol=0.01)
    assert stream.offset[1] < 0.1


JUMPS = [
    rigid(np.eye(3), np.array([1.0, 0, 0])),
    rigid(Rotation.from_euler("z", 30, degrees=True).as_matrix(), np.zeros(3)),
]


@pytest.mark.parametrize("jump", JUMPS)
def test_a_large_loop_closure_increments_reset_counter_and_jumps(jump):
    stream = PoseStream()
    for k in range(10):
        feed(stream, k, moving(k))
    after = feed(stream, 10, jump @ moving(10), events=frozenset({Event.LOOP_CLOSURE}), reference=moving(10))
    assert after.reset_counter == 1 and stream.reset_reasons == {"loop_closure": 1}
    np.testing.assert_allclose(after.position_local, (jump @ moving(10))[:3, 3], atol=1e-9)


@pytest.mark.parametrize("event", [Event.KEYFRAME_SWITCH, Event.POSE_GRAPH])
@pytest.mark.parametrize(
    "jump",  # beyond the reset limits, within the offset limits
    [
        rigid(np.eye(3), np.array([0.9, 0, 0])),
        rigid(Rotation.from_euler("z", 20, degrees=True).as_matrix(), np.zeros(3)),
    ],
)
def test_keyframe_switches_and_plain_pose_graph_corrections_never_reset(jump, event):
    """A new keyframe's SLAM pose, or a PGO without a loop, is an estimate's noise: always blended."""
    stream = PoseStream()
    for k in range(10):
        before = feed(stream, k, moving(k))
    after = feed(stream, 10, jump @ moving(10), events=frozenset({event}), reference=moving(10))
    assert after.reset_counter == 0 and stream.blends == 1
    np.testing.assert_allclose(after.position_local - before.position_local, moving(10)[:3, 3] - moving(9)[:3, 3])


def test_a_small_loop_closure_is_blended():
    stream = PoseStream()
    for k in range(10):
        feed(stream, k, moving(k))
    small = rigid(np.eye(3), np.array([0.05, 0.0, 0.0]))
    after = feed(stream, 10, small @ moving(10), events=frozenset({Event.LOOP_CLOSURE}), reference=moving(10))
    assert after.reset_counter == 0


def test_corrections_faster_than_the_blend_re_anchor_at_the_offset_limit():
    stream = PoseStream(StreamParams(max_offset_m=1.0))
    drift = np.eye(4)
    for k in range(40):
        reference = drift @ moving(k)
        drift = rigid(np.eye(3), np.array([0.3, 0.0, 0.0])) @ drift  # 0.3 m a frame; the blend pays back 8 mm
        feed(stream, k, drift @ moving(k), events=frozenset({Event.KEYFRAME_SWITCH}), reference=reference)
    assert 8 <= stream.resets <= 10 and set(stream.reset_reasons) == {"offset_limit"}


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-20.0, 20.0), st.sampled_from(list(Event))),
        min_size=1,
        max_size=6,
    ),
    st.integers(3, 12),
    st.floats(0.0, 2.0),
)
def test_the_published_pose_moves_with_the_raw_pose_plus_at_most_the_blend_rate(corrections, every, speed):
    """Between frames, published minus raw motion stays within the blend rate, except at a reset."""
    params = StreamParams()
    stream = PoseStream(params)
    anchor, events_at = np.eye(4), {}
    for n, (dx, dy, dyaw, event) in enumerate(corrections):
        events_at[(n + 1) * every] = (
            rigid(Rotation.from_euler("z", dyaw, degrees=True).as_matrix(), [dx, dy, 0]),
            event,
        )
    previous = None
    dt = FRAME_NS * 1e-9
    for k in range(len(corrections) * every + 5):
        truth = moving(k, speed)
        reference = anchor @ truth  # this frame under the old anchor
        events = frozenset()
        if k in events_at:
            jump, event = events_at[k]
            anchor = jump @ anchor
            events = frozenset({event})
        raw = anchor @ truth
        reasons = dict(stream.reset_reasons)
        resets = stream.resets
        sample = feed(stream, k, raw, events=events, reference=reference)
        published = rigid(
            Rotation.from_quat(sample.quat_wxyz_local_body[[1, 2, 3, 0]]).as_matrix(), sample.position_local
        )
        if previous is not None and stream.resets == resets:
            # what the previous frame's offset makes of this frame's pose under the previous anchor
            old_offset_position = previous[0][:3, 3] - previous[1][:3, 3]
            old_offset_rotation = previous[0][:3, :3] @ previous[1][:3, :3].T
            expected = rigid(old_offset_rotation @ reference[:3, :3], reference[:3, 3] + old_offset_position)
            metres, degrees = pose_jump(published, expected)
            assert metres <= params.max_blend_speed_m_s * dt + 1e-9
            assert degrees <= params.max_blend_rate_deg_s * dt + 1e-6
        elif previous is not None:
            (reason,) = [r for r, n in stream.reset_reasons.items() if n > reasons.get(r, 0)]
            allowed = {"offset_limit"} | {e.value for e in events if e in (Event.LOOP_CLOSURE, Event.SCALE)}
            assert reason in allowed  # a keyframe switch or a plain PGO never resets by itself
            np.testing.assert_allclose(published, raw, atol=1e-9)  # a reset publishes the pose as is
        previous = (published, raw)


def test_forced_reset_and_wrap_at_256():
    stream = PoseStream()
    feed(stream, 0, moving(0))
    for k in range(1, 258):
        sample = feed(stream, k, moving(k), events=frozenset({Event.SCALE}))
    assert sample.reset_counter == 257 % 256
    assert stream.resets == 257 and stream.reset_reasons == {"scale": 257}


def test_loss_is_reported_with_the_last_pose_then_a_long_loss_relocalises():
    stream = PoseStream(StreamParams(max_gap_s=0.3))
    for k in range(5):
        good = feed(stream, k, moving(k))
    lost = [feed(stream, k, None) for k in range(5, 20)]  # 0.5 s
    assert all(s.quality == -1 and s.lost for s in lost)
    np.testing.assert_allclose(lost[-1].position_local, good.position_local)
    assert lost[0].pose_covariance[0, 0] == LOST_POSITION_VAR
    back = feed(stream, 20, moving(20) @ rigid(np.eye(3), np.array([0.0, 0.0, 0.5])))  # came back 0.5 m off
    assert back.reset_counter == 1 and back.quality == 90 and stream.reset_reasons == {"relocalisation": 1}


def test_a_relocalisation_that_agrees_with_the_prediction_is_blended():
    stream = PoseStream(StreamParams(max_gap_s=0.3))
    for k in range(5):
        feed(stream, k, moving(k))
    for k in range(5, 20):
        feed(stream, k, None)
    assert feed(stream, 20, moving(20)).reset_counter == 0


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
def test_the_reset_limit_grows_with_the_scene_depth(depth_m, resets):
    track = TrackResult(3, np.eye(4), 200, 180, 90, 0.5, depth_m, 5.0, 250.0)
    stream = PoseStream()
    for k in range(10):
        stream.update(moving(k), track, capture_ns=k * FRAME_NS, seq=k, metric_scale=1.0)
    jump = rigid(np.eye(3), np.array([0.18, 0.0, 0.0]))  # 9 % of 2 m, 36 % of 0.5 m
    loop = frozenset({Event.LOOP_CLOSURE})
    after = stream.update(
        jump @ moving(10), track, capture_ns=10 * FRAME_NS, seq=10, metric_scale=1.0, events=loop, reference=moving(10)
    )
    assert after.reset_counter == resets


def test_an_implausible_jump_is_not_sent_as_good():
    """5 m in one frame (150 m/s) from tracking alone: sent as lost; if tracking stays there, it is a relocalisation."""
    stream = PoseStream()
    for k in range(10):
        feed(stream, k, moving(k))
    jumped = moving(10)
    jumped[:3, 3] += [5.0, 0.0, 0.0]
    glitch = feed(stream, 10, jumped)
    assert glitch.lost and stream.implausible == 1
    assert not feed(stream, 11, moving(11)).lost  # one glitch, then back: tracking goes on without a reset
    assert stream.reset_counter == 0
    far = moving(12)
    far[:3, 3] += [5.0, 0.0, 0.0]
    assert feed(stream, 12, far).lost
    later = moving(13)
    later[:3, 3] += [5.0, 0.0, 0.0]
    sample = feed(stream, 13, later)
    assert not sample.lost and stream.reset_counter == 1  # it stayed there: relocalised, a genuine jump


def test_quality_falls_with_the_reprojection_error():
    sharp = PoseStream().update(np.eye(4), GOOD, capture_ns=0, seq=0, metric_scale=1.0)
    blurred_track = TrackResult(3, np.eye(4), 200, 180, 90, 4.0, 2.0, 5.0, 250.0)
    blurred = PoseStream().update(np.eye(4), blurred_track, capture_ns=0, seq=0, metric_scale=1.0)
    assert sharp.quality == 90 and blurred.quality == round(90 / 4.0)
