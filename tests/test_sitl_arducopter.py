"""vista-edge's MAVLink stream fused by a real ArduCopter (4.7 SITL, EKF3), configured from docs/flight-controller.md.

One SITL (its default `quad` model: the vehicle sits on its pad) serves every test here: it gets
the documented ArduPilot parameter block over MAVLink, and vista-edge's `MavlinkOutput` talks to
its SERIAL1 on loopback, exactly as a companion computer would.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from live_helpers import free_udp_port
from pymavlink import mavutil
from sitl_helpers import Sitl, documented_ardupilot_parameters, running_sitl

from runtime.outputs.link import parse_endpoint
from runtime.outputs.mavlink import GpsOrigin, MavlinkConfig, MavlinkOutput
from runtime.stream.sample import PoseSample

pytestmark = pytest.mark.slow


def free_tcp_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


POSE_RATE_HZ = 30.0
# Where the still camera sits in the local FRD frame: off the origin, so "follows the pose" is a real check.
STILL_POSITION = np.array([0.4, -0.3, -0.2])
ORIGIN = GpsOrigin(-35.363261, 149.165230, 584.0)  # the docs' negative-latitude example (docs/live.md)
FUSED_TEXT = r"EKF3 IMU0 is using external nav data"


class StillCamera:
    """Streams the same pose at the camera rate from a thread, until paused or stopped."""

    def __init__(self, output: MavlinkOutput) -> None:
        self.output = output
        self.streaming = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="still-camera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.wait(1.0 / POSE_RATE_HZ):
            if not self.streaming.is_set():
                continue
            self.output.submit(
                PoseSample(
                    capture_ns=time.monotonic_ns(),
                    seq=seq,
                    position_local=STILL_POSITION,
                    quat_wxyz_local_body=np.array([1.0, 0.0, 0.0, 0.0]),
                    velocity_body=np.zeros(3),
                    angular_velocity_body=np.zeros(3),
                    pose_covariance=np.diag([1e-4] * 3 + [1e-4] * 3),
                    velocity_covariance=np.eye(3) * 1e-3,
                    quality=90,
                    reset_counter=0,
                    keyframe_id=0,
                    tracked_points=300,
                    inliers=280,
                )
            )
            seq += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.output.close()


@dataclass(frozen=True)
class Copter:
    sitl: Sitl
    camera: StillCamera  # vista-edge's MAVLink output on SERIAL1 (UDP), fed a still pose
    serial2_tcp_port: int  # SITL's SERIAL2, a TCP server


@pytest.fixture(scope="module")
def copter(tmp_path_factory) -> Iterator[Copter]:
    """SITL configured from docs/flight-controller.md, with vista-edge's MAVLink output on its companion port.

    SERIAL2 is a TCP server too, for the `tcp:` link test.
    """
    port = free_udp_port()
    parameters = {
        ("SERIAL1_PROTOCOL" if name.startswith("SERIAL") else name): value
        for name, value in documented_ardupilot_parameters().items()
    }
    serial2 = free_tcp_port()
    workdir = tmp_path_factory.mktemp("sitl")
    with running_sitl(workdir, f"udpclient:127.0.0.1:{port}", extra=("--serial2", f"tcp:{serial2}")) as sitl:
        sitl.configure(parameters)
        config = MavlinkConfig(parse_endpoint(f"udpin:127.0.0.1:{port}"), gps_origin=ORIGIN)
        camera = StillCamera(MavlinkOutput(config))
        try:
            sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
            sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5)
            yield Copter(sitl, camera, serial2)
        finally:
            camera.close()


def test_still_camera_on_the_pad_is_fused_and_arms(copter):
    sitl, camera = copter.sitl, copter.camera
    assert sitl.wait_text(r"EKF3 IMU0 origin set", 20.0), sitl.texts()  # --gps-origin, sent from the start
    refused = time.monotonic()
    assert not sitl.arm(timeout_s=2.0), "armed with no vision stream"
    print("arming with no stream:", sitl.texts(refused))
    started = time.monotonic()
    camera.streaming.set()
    assert sitl.wait_text(FUSED_TEXT, 20.0, started), sitl.texts(started)
    fused_after_s = time.monotonic() - started
    assert fused_after_s < 15.0

    # The EKF's position is the pose we send (it starts there and stays).
    time.sleep(2.0)
    recent = np.array([[m.x, m.y, m.z] for m in sitl.of_type("LOCAL_POSITION_NED", time.monotonic() - 1.0)])
    assert len(recent) >= 5
    np.testing.assert_allclose(np.median(recent, axis=0), STILL_POSITION, atol=0.05)
    flags = sitl.of_type("EKF_STATUS_REPORT")[-1].flags
    assert flags & mavutil.mavlink.EKF_POS_HORIZ_REL and flags & mavutil.mavlink.EKF_POS_HORIZ_ABS

    # What vista-edge learnt from the real autopilot: ATTITUDE only comes because we asked for it.
    state = camera.output.state
    assert state.target_system == 1 and state.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert state.attitude is not None and abs(state.attitude.roll_rad) < 0.05
    assert time.monotonic_ns() - state.attitude.received_ns < 1e9
    assert state.origin_echoed
    # Our TIMESYNC answers are addressed to the autopilot, so it does not forward them to the GCS.
    assert not [m for m in sitl.of_type("TIMESYNC") if m.get_srcComponent() == 197]
    assert [m for m in sitl.of_type("HEARTBEAT") if m.get_srcComponent() == 197], "our messages are routed"

    for mode in ("GUIDED", "LOITER"):
        sitl.set_mode(mode)
        since = time.monotonic()
        assert sitl.arm(timeout_s=20.0), f"{mode} did not arm: {sitl.texts(since)[-6:]}"
        sitl.disarm()


def test_stream_loss_stops_aiding_and_its_return_is_fused_again(copter):
    sitl, camera = copter.sitl, copter.camera
    camera.streaming.set()
    assert sitl.wait_text(FUSED_TEXT, 20.0), sitl.texts()
    stopped = time.monotonic()
    camera.streaming.clear()  # the camera cable is pulled: no more poses, heartbeats go on
    assert sitl.wait_text(r"EKF3 IMU0 stopped aiding", 30.0, stopped), sitl.texts(stopped)
    resumed = time.monotonic()
    camera.streaming.set()
    assert sitl.wait_text(FUSED_TEXT, 20.0, resumed), sitl.texts(resumed)
    time.sleep(1.5)
    recent = np.array([[m.x, m.y, m.z] for m in sitl.of_type("LOCAL_POSITION_NED", time.monotonic() - 1.0)])
    np.testing.assert_allclose(np.median(recent, axis=0), STILL_POSITION, atol=0.1)


def test_a_tcp_link_reaches_the_same_autopilot(copter):
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"tcp:127.0.0.1:{copter.serial2_tcp_port}")))
    try:
        deadline = time.monotonic() + 10.0
        while output.state.attitude is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert output.state.target_system == 1
        assert output.state.attitude is not None, "no ATTITUDE over tcp: (requested with SET_MESSAGE_INTERVAL)"
    finally:
        output.close()
    assert output.counts.by_message.get("HEARTBEAT", 0) >= 1 and output.counts.link_down == 0
