"""vista-edge's ODOMETRY read the way PX4 reads it (no PX4 SITL here: see docs/flight-controller.md, "PX4").

`px4_visual_odometry` restates, field by field, what PX4 1.15+ takes from an ODOMETRY message
(`mavlink_receiver.cpp`, `handle_message_odometry` → the `vehicle_visual_odometry` topic EKF2
subscribes to) and `px4_fused_variances` / `px4_quality_passes` what EKF2 then does with it
(`EKF2.cpp` `UpdateExtVisionSample`, `ev_control.cpp`). The messages judged are the bytes
vista-edge's `MavlinkOutput` puts on a UDP link after a PX4 heartbeat, decoded by pymavlink.
"""

from __future__ import annotations

import math
import re
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import REPO
from live_helpers import MavReader, free_udp_port, socket_reader
from pymavlink.dialects.v20 import common as mavlink2

from runtime.outputs.link import parse_endpoint
from runtime.outputs.mavlink import MavlinkConfig, MavlinkOutput
from runtime.stream.sample import PoseSample

# The upper-right triangle of a row-major 6x6 matrix holds its diagonal at these indices.
DIAGONAL = (0, 6, 11, 15, 18, 20)
FRAME_S = 1 / 30  # a camera's pace (vista-edge caps the stream at 50 Hz)
FLIGHT_CONTROLLER_DOC = REPO / "docs" / "flight-controller.md"
PX4_PARAMETERS_MARK = "PX4 parameters for vista-edge as the only position source"
VISUAL = {
    mavlink2.MAV_ESTIMATOR_TYPE_UNKNOWN,
    mavlink2.MAV_ESTIMATOR_TYPE_NAIVE,
    mavlink2.MAV_ESTIMATOR_TYPE_VISION,
    mavlink2.MAV_ESTIMATOR_TYPE_VIO,
}


def px4_visual_odometry(odom: mavlink2.MAVLink_odometry_message) -> dict | None:
    """The `vehicle_visual_odometry` sample PX4 publishes for this ODOMETRY, None if EKF2 never sees it.

    MOCAP goes to another topic and other estimator types are dropped; a pose frame other than
    LOCAL_NED/FRD/FLU/ENU, a non-finite position or quaternion, or a velocity frame PX4 does not
    know leaves that part unset (NaN).
    """
    if odom.estimator_type not in VISUAL:
        return None
    frames = {mavlink2.MAV_FRAME_LOCAL_NED: "NED", mavlink2.MAV_FRAME_LOCAL_FRD: "FRD"}
    nan3 = [math.nan] * 3
    sample = {"pose_frame": None, "position": nan3, "position_variance": nan3, "q": [math.nan] * 4}
    position = [odom.x, odom.y, odom.z]
    if all(map(math.isfinite, position)) and odom.frame_id in frames:
        sample["pose_frame"] = frames[odom.frame_id]
        sample["position"] = position
        sample["position_variance"] = [odom.pose_covariance[i] for i in DIAGONAL[:3]]
    if all(map(math.isfinite, odom.q)):
        sample["q"] = list(odom.q)
        sample["orientation_variance"] = [odom.pose_covariance[i] for i in DIAGONAL[3:]]
    velocity = [odom.vx, odom.vy, odom.vz]
    if all(map(math.isfinite, velocity)) and odom.child_frame_id == mavlink2.MAV_FRAME_BODY_FRD:
        sample["velocity_frame"] = "BODY_FRD"
        sample["velocity"] = velocity
        sample["velocity_variance"] = [odom.velocity_covariance[i] for i in DIAGONAL[:3]]
    sample.update(time_usec=odom.time_usec, reset_counter=odom.reset_counter, quality=odom.quality)
    return sample


def px4_fused_variances(variances: list[float], noise: float, noise_from_parameters: int) -> list[float]:
    """EKF2's measurement variances: the sent ones floored at noise² (EKF2_EV_NOISE_MD 0, all finite), else noise²."""
    if noise_from_parameters == 0 and all(map(math.isfinite, variances)):
        return [max(noise**2, v) for v in variances]
    return [noise**2] * 3


def px4_quality_passes(quality: int, minimum: int) -> bool:
    """EKF2's quality check: off while EKF2_EV_QMIN <= 0, else quality >= EKF2_EV_QMIN."""
    return minimum <= 0 or quality >= minimum


def documented_px4_parameters() -> dict[str, float]:
    """The `NAME VALUE` lines of docs/flight-controller.md's PX4 parameter block."""
    _, found, rest = FLIGHT_CONTROLLER_DOC.read_text().partition(PX4_PARAMETERS_MARK)
    assert found, f"{FLIGHT_CONTROLLER_DOC} has no {PX4_PARAMETERS_MARK!r} block"
    block = rest.split("```", 2)[1]
    lines = (re.match(r"^([A-Z][A-Z0-9_]+)\s+(-?[0-9.]+)\b", line.strip()) for line in block.splitlines())
    return {m.group(1): float(m.group(2)) for m in lines if m}


def tracked_sample(seq: int, *, quality: int = 80, reset_counter: int = 0) -> PoseSample:
    """A tracked pose whose covariance diagonals all differ, with off-diagonal terms to be ignored."""
    pose_covariance = np.diag([0.011, 0.012, 0.013, 0.0021, 0.0022, 0.0023])
    pose_covariance[0, 1] = pose_covariance[1, 0] = 0.005
    pose_covariance[2, 5] = pose_covariance[5, 2] = 0.0007
    return PoseSample(
        capture_ns=time.monotonic_ns(),
        seq=seq,
        position_local=np.array([0.5 + 0.01 * seq, -0.25, -1.2]),
        quat_wxyz_local_body=np.array([math.cos(0.2), 0.0, 0.0, math.sin(0.2)]),  # 23 deg of yaw
        velocity_body=np.array([0.3, -0.1, 0.05]),
        angular_velocity_body=np.array([0.0, 0.0, 0.1]),
        pose_covariance=pose_covariance,
        velocity_covariance=np.diag([0.031, 0.032, 0.033]),
        quality=quality,
        reset_counter=reset_counter,
        keyframe_id=0,
        tracked_points=200,
        inliers=150,
    )


def lost_sample(seq: int) -> PoseSample:
    """What the pose stream sends while tracking is lost (runtime.stream.pose_stream): quality -1, 100 m²."""
    return PoseSample(
        capture_ns=time.monotonic_ns(),
        seq=seq,
        position_local=np.array([0.5, -0.25, -1.2]),
        quat_wxyz_local_body=np.array([1.0, 0.0, 0.0, 0.0]),
        velocity_body=np.zeros(3),
        angular_velocity_body=np.zeros(3),
        pose_covariance=np.diag([100.0] * 3 + [1.0] * 3),
        velocity_covariance=np.eye(3) * 100.0,
        quality=-1,
        reset_counter=0,
        keyframe_id=0,
        tracked_points=0,
        inliers=0,
    )


@dataclass(frozen=True)
class Px4Link:
    output: MavlinkOutput  # vista-edge's output, talking to the fake PX4
    reader: MavReader  # what reached the fake PX4
    send: Callable[[mavlink2.MAVLink_message], None]  # a message from the fake PX4 to vista-edge


@pytest.fixture
def px4():
    """A UDP socket playing a PX4 autopilot (heartbeat: MAV_AUTOPILOT_PX4) and vista-edge's output on it."""
    port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}"), messages="vision"))
    sock.settimeout(2.0)
    _, address = sock.recvfrom(65535)  # our first heartbeat
    encoder = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def send(message: mavlink2.MAVLink_message) -> None:
        sock.sendto(message.pack(encoder), address)

    send(encoder.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 4))
    reader = socket_reader(sock)
    reader.pump(0.2)
    yield Px4Link(output, reader, send)
    output.close()
    sock.close()


def test_px4_reads_every_field_it_uses_from_our_odometry(px4):
    output, reader = px4.output, px4.reader
    samples = []
    for seq in range(6):
        samples.append(tracked_sample(seq, reset_counter=seq // 3))  # captured now: the rate cap reads capture_ns
        output.submit(samples[-1])
        time.sleep(FRAME_S)
    reader.pump(0.3)
    odometry = reader.of_type("ODOMETRY")
    assert len(odometry) == len(samples), "PX4 takes ODOMETRY even with --mavlink-messages vision"
    for sent, message in zip(samples, odometry, strict=True):
        read = px4_visual_odometry(message)
        assert read is not None, "estimator VIO: published to vehicle_visual_odometry, which EKF2 fuses"
        assert read["pose_frame"] == "FRD"  # LOCAL_FRD: not north-aligned, EKF2 rotates it onto its heading
        np.testing.assert_allclose(read["position"], sent.position_local, atol=1e-6)
        np.testing.assert_allclose(read["q"], sent.quat_wxyz_local_body, atol=1e-6)  # body -> local, w first
        assert read["velocity_frame"] == "BODY_FRD"
        np.testing.assert_allclose(read["velocity"], sent.velocity_body, atol=1e-6)
        np.testing.assert_allclose(read["position_variance"], np.diag(sent.pose_covariance)[:3], rtol=1e-6)
        np.testing.assert_allclose(read["orientation_variance"], np.diag(sent.pose_covariance)[3:], rtol=1e-6)
        np.testing.assert_allclose(read["velocity_variance"], np.diag(sent.velocity_covariance), rtol=1e-6)
        assert read["reset_counter"] == sent.reset_counter and read["quality"] == sent.quality
        assert read["time_usec"] == sent.capture_ns // 1000


def test_time_usec_is_on_the_clock_our_timesync_answers_with(px4):
    """PX4 maps time_usec onto its own clock with the offset it measures from our TIMESYNC replies."""
    before_ns = time.monotonic_ns()
    px4.output.submit(tracked_sample(0))
    px4.reader.pump(0.1)
    # PX4's request: tc1 = 0, ts1 = its own stamp; our reply's tc1 is our clock, in ns.
    px4.send(mavlink2.MAVLink_timesync_message(0, 42_000_000))
    px4.reader.pump(0.3)
    reply = next(m for m in px4.reader.of_type("TIMESYNC") if m.ts1 == 42_000_000)
    odometry = px4.reader.of_type("ODOMETRY")[-1]
    assert before_ns <= odometry.time_usec * 1000 <= reply.tc1  # one clock: ODOMETRY's µs, TIMESYNC's ns


def test_a_lost_frame_never_reaches_px4_whose_default_would_fuse_it(px4):
    output, reader = px4.output, px4.reader
    output.submit(tracked_sample(0))
    time.sleep(FRAME_S)
    output.submit(lost_sample(1))
    time.sleep(FRAME_S)
    output.submit(tracked_sample(2))
    reader.pump(0.3)
    sent = [px4_visual_odometry(m) for m in reader.of_type("ODOMETRY")]
    assert [read["quality"] for read in sent] == [tracked_sample(0).quality] * 2
    assert output.counts.skipped_lost == 1
    assert px4_quality_passes(lost_sample(1).quality, 0), "PX4's default EKF2_EV_QMIN 0 would have fused it"


def test_the_readme_px4_block_drops_lost_frames_and_floors_at_the_measured_noise(px4):
    output, reader = px4.output, px4.reader
    parameters = documented_px4_parameters()
    output.submit(tracked_sample(0))
    reader.pump(0.3)
    (tracked,) = (px4_visual_odometry(m) for m in reader.of_type("ODOMETRY"))
    minimum = int(parameters["EKF2_EV_QMIN"])
    assert px4_quality_passes(tracked["quality"], minimum) and not px4_quality_passes(lost_sample(1).quality, minimum)
    assert parameters["EKF2_EV_NOISE_MD"] == 0  # the sent variances count, the parameters are floors
    fused = px4_fused_variances(tracked["position_variance"], parameters["EKF2_EVP_NOISE"], 0)
    assert fused == [parameters["EKF2_EVP_NOISE"] ** 2] * 3, "our variances sit below the measured error"
    velocity = px4_fused_variances(tracked["velocity_variance"], parameters["EKF2_EVV_NOISE"], 0)
    assert velocity == [parameters["EKF2_EVV_NOISE"] ** 2] * 3
    assert parameters["EKF2_EVA_NOISE"] >= 0.05  # PX4's own minimum for this parameter
    assert int(parameters["EKF2_EV_CTRL"]) == 15  # horizontal + vertical position, velocity, yaw
