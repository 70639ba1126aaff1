"""Camera -> body FRD -> levelled local frame: mountings, lever arm, levelling, parsing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from runtime.stream.frames import (
    BODY_R_CAM_DOWN,
    BODY_R_CAM_FORWARD,
    LocalFrame,
    level_rotation,
    parse_mounting,
    quat_wxyz,
    roll_pitch_from_accel,
)
from vista_edge.errors import ConfigError
from vista_edge.geometry.se3 import from_rotation_translation as rigid

angles = st.floats(-1.2, 1.2)


def camera_pose(rotvec, position) -> np.ndarray:
    return rigid(Rotation.from_rotvec(rotvec).as_matrix(), np.asarray(position, dtype=float))


def test_mountings_are_proper_rotations():
    for R in (BODY_R_CAM_FORWARD, BODY_R_CAM_DOWN):
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_forward_camera_moving_along_its_optical_axis_flies_forward():
    frame = LocalFrame(parse_mounting("forward"), np.eye(4), np.eye(3))
    moved = frame.local_T_body(camera_pose([0, 0, 0], [0.2, 0.1, 1.0]), metric_scale=2.0)
    # camera z (forward) -> body x, camera x (right) -> body y, camera y (down) -> body z
    np.testing.assert_allclose(moved[:3, 3], [2.0, 0.4, 0.2], atol=1e-12)


def test_down_camera_image_top_is_the_nose():
    frame = LocalFrame(parse_mounting("down"), np.eye(4), np.eye(3))
    moved = frame.local_T_body(camera_pose([0, 0, 0], [0.0, -1.0, 0.5]), metric_scale=1.0)
    np.testing.assert_allclose(moved[:3, 3], [1.0, 0.0, 0.5], atol=1e-12)  # image up = forward, z = down


@settings(max_examples=40, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(angles, angles, angles), angles, angles, st.floats(0.1, 10))
def test_start_pose_is_the_levelled_origin(rotvec, position, roll, pitch, scale):
    mounting = parse_mounting("0,-20,5", "0.1,0.02,-0.05")
    start = camera_pose(rotvec, position)
    frame = LocalFrame(mounting, start, level_rotation(roll, pitch))
    local = frame.local_T_body(start, scale)
    np.testing.assert_allclose(local[:3, 3], 0.0, atol=1e-9)
    np.testing.assert_allclose(local[:3, :3], level_rotation(roll, pitch), atol=1e-9)
    yaw, _, got_roll = Rotation.from_matrix(local[:3, :3]).as_euler("ZYX")
    assert yaw == pytest.approx(0.0, abs=1e-9) and got_roll == pytest.approx(roll, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(angles, angles, angles), st.floats(0.1, 10))
def test_lever_arm_rotates_with_the_body_and_scale_scales_distances(rotvec, step, scale):
    mounting = parse_mounting("forward", "0.3,0,0")
    frame = LocalFrame(mounting, np.eye(4), np.eye(3))
    later = camera_pose(rotvec, step)
    local = frame.local_T_body(later, scale)
    # the camera's local position is the body's plus the rotated lever arm, whatever the scale
    camera_local = local @ mounting.body_T_cam
    start_camera_local = frame.local_T_body(np.eye(4), scale) @ mounting.body_T_cam
    distance = np.linalg.norm(camera_local[:3, 3] - start_camera_local[:3, 3])
    assert distance == pytest.approx(scale * np.linalg.norm(step), rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_gravity_gives_back_roll_and_pitch(roll, pitch):
    local_R_body = level_rotation(roll, pitch)
    specific_force_body = local_R_body.T @ np.array([0.0, 0.0, -9.81])  # at rest: up, against gravity
    got_roll, got_pitch = roll_pitch_from_accel(specific_force_body)
    assert got_roll == pytest.approx(roll, abs=1e-9) and got_pitch == pytest.approx(pitch, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.tuples(angles, angles, angles))
def test_quaternion_is_wxyz_with_nonnegative_w(rotvec):
    R = Rotation.from_rotvec(rotvec).as_matrix()
    q = quat_wxyz(R)
    assert q[0] >= 0
    np.testing.assert_allclose(Rotation.from_quat(np.roll(q, -1)).as_matrix(), R, atol=1e-12)


@pytest.mark.parametrize("mount", ["sideways", "1,2", "a,b,c"])
def test_bad_mounting_is_a_config_error(mount):
    with pytest.raises(ConfigError, match="--camera-mount"):
        parse_mounting(mount)


def test_bad_lever_arm_is_a_config_error():
    with pytest.raises(ConfigError, match="--camera-lever-arm"):
        parse_mounting("forward", "0.1,0.2")
