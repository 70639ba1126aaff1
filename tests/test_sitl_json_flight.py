"""A moving flight in lock-step with ArduCopter SITL through its JSON physics backend.

The test is the vehicle's physics: it answers every SITL servo packet with the true state of
a known trajectory (on the pad, then a smooth 2 m circle), IMU computed from it, so
ArduPilot's own IMU agrees with the motion. vista-edge's `MavlinkOutput` streams that
trajectory as the vision pose; EKF3 must keep using it for the whole flight, follow it within
a stated bound with its innovations inside the gates, and jump at once when `reset_counter`
announces a re-anchored pose. (The poses are the ground truth, not SLAM on rendered frames:
this tests the output and the flight controller's fusion, not tracking accuracy.)
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from flight_physics import GRAVITY, JsonBackend
from live_helpers import free_udp_port
from pymavlink import mavutil
from sitl_helpers import JSON_PORT_BASE, documented_ardupilot_parameters, free_instance, running_sitl

from runtime.outputs.link import parse_endpoint
from runtime.outputs.mavlink import GpsOrigin, MavlinkConfig, MavlinkOutput
from runtime.stream.sample import PoseSample

pytestmark = pytest.mark.slow

ON_PAD_S = 12.0  # physics time before the circle starts
RADIUS_M = 2.0
OMEGA = 2 * math.pi / 20.0  # a 20 s lap, 0.63 m/s
SPIN_UP_S = 2.0  # the angular rate reaches OMEGA with this time constant: velocity is continuous
RESET_AT_S = ON_PAD_S + 25.0  # vision re-anchored 1 m away, reset_counter 0 -> 1
RESET_OFFSET = np.array([1.0, 0.0, 0.0])
END_S = RESET_AT_S + 8.0
FOLLOW_BOUND_M = 0.15  # LOCAL_POSITION_NED against the sent pose, while moving


def truth(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NED position, velocity and acceleration at physics time t (level, heading north)."""
    u = max(0.0, t - ON_PAD_S)
    decay = math.exp(-u / SPIN_UP_S)
    theta = OMEGA * (u - SPIN_UP_S * (1.0 - decay))
    rate, rate_dot = OMEGA * (1.0 - decay), OMEGA / SPIN_UP_S * decay if u > 0 else 0.0
    tangent, normal = (
        np.array([math.cos(theta), math.sin(theta), 0.0]),
        np.array([-math.sin(theta), math.cos(theta), 0]),
    )
    position = RADIUS_M * np.array([math.sin(theta), 1.0 - math.cos(theta), 0.0])
    return position, RADIUS_M * rate * tangent, RADIUS_M * (rate_dot * tangent + rate**2 * normal)


def circle_state(time_s: float) -> dict:
    """The JSON backend's state of the trajectory at physics time `time_s` (level, heading north)."""
    position, velocity, accel = truth(time_s)
    return {
        "imu": {"gyro": [0.0, 0.0, 0.0], "accel_body": [*accel[:2], accel[2] - GRAVITY]},
        "position": position.tolist(),
        "velocity": velocity.tolist(),
        "quaternion": [1.0, 0.0, 0.0, 0.0],
    }


def vision_sample(seq: int, t: float) -> PoseSample:
    position, velocity, _ = truth(t)
    reset = t >= RESET_AT_S
    return PoseSample(
        capture_ns=time.monotonic_ns(),
        seq=seq,
        position_local=position + (RESET_OFFSET if reset else 0.0),
        quat_wxyz_local_body=np.array([1.0, 0.0, 0.0, 0.0]),
        velocity_body=velocity,
        angular_velocity_body=np.zeros(3),
        pose_covariance=np.diag([1e-4] * 6),
        velocity_covariance=np.eye(3) * 1e-3,
        quality=90,
        reset_counter=int(reset),
        keyframe_id=0,
        tracked_points=300,
        inliers=280,
    )


def test_a_moving_flight_stays_fused_and_follows_the_stream(tmp_path):
    instance = free_instance()
    physics = JsonBackend(JSON_PORT_BASE + 10 * instance, circle_state)
    port = free_udp_port()
    parameters = {
        ("SERIAL1_PROTOCOL" if name.startswith("SERIAL") else name): value
        for name, value in documented_ardupilot_parameters().items()
    }
    try:
        with running_sitl(tmp_path, f"udpclient:127.0.0.1:{port}", model="JSON:127.0.0.1", instance=instance) as sitl:
            sitl.configure(parameters)
            output = MavlinkOutput(
                MavlinkConfig(parse_endpoint(f"udpin:127.0.0.1:{port}"), gps_origin=GpsOrigin(-35.36, 149.16, 584))
            )
            sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
            sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5)
            errors, reset_errors, seq = [], [], 0
            deadline = time.monotonic() + END_S + 30.0
            try:
                while physics.time_s < END_S and time.monotonic() < deadline:
                    sample = vision_sample(seq, physics.time_s)
                    output.submit(sample)
                    seq += 1
                    time.sleep(1 / 30)
                    latest = sitl.of_type("LOCAL_POSITION_NED", time.monotonic() - 0.15)
                    if not latest or physics.time_s < ON_PAD_S or RESET_AT_S <= physics.time_s < RESET_AT_S + 2.0:
                        continue  # on the pad, or the EKF taking the reset in
                    error = np.linalg.norm([latest[-1].x, latest[-1].y, latest[-1].z] - sample.position_local)
                    (reset_errors if physics.time_s > RESET_AT_S else errors).append(error)
            finally:
                output.close()
            texts = sitl.texts()
            reports = [m for m in sitl.of_type("EKF_STATUS_REPORT")]
    finally:
        physics.close()
    assert physics.time_s >= END_S, f"the flight did not finish: physics at {physics.time_s:.1f} s"
    assert "EKF3 IMU0 is using external nav data" in texts
    assert not [t for t in texts if "stopped aiding" in t or "EKF variance" in t or "lane switch" in t], texts
    assert len(errors) > 200 and len(reset_errors) > 30
    assert np.median(errors) < 0.05 and max(errors) < FOLLOW_BOUND_M, (np.median(errors), max(errors))
    assert max(reset_errors) < FOLLOW_BOUND_M  # it jumped with the reset, no slow drift across 1 m
    # Innovation test ratios (1 = at the gate) stay well inside the gates all along.
    assert max(m.pos_horiz_variance for m in reports) < 1.0 and max(m.velocity_variance for m in reports) < 1.0
