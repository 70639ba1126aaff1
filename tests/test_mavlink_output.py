"""MAVLink output decoded by pymavlink over UDP and TCP loopback and a pty pair (serial)."""

from __future__ import annotations

import os
import socket
import time

import numpy as np
import pytest
from live_helpers import fd_reader, flight_controller_packets, free_udp_port, make_sample, socket_reader
from pymavlink.dialects.v20 import common as mavlink2

from runtime.outputs import mavlink
from runtime.outputs.link import parse_endpoint
from runtime.outputs.mavlink import GpsOrigin, MavlinkConfig, MavlinkOutput
from vista_edge.errors import LinkError

FRAME_NS = 33_333_333


@pytest.fixture
def udp_pair():
    port = free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    yield sock, port
    sock.close()


def stream(output: MavlinkOutput, count: int, period_ns: int = FRAME_NS, **kwargs) -> None:
    start = time.monotonic_ns()
    for seq in range(count):
        output.submit(make_sample(seq, start + seq * period_ns, **kwargs))
        time.sleep(period_ns * 1e-9)


def test_odometry_over_udp_has_the_frames_ardupilot_accepts(udp_pair):
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")))
    reader = socket_reader(sock)
    stream(output, 30)
    reader.pump(0.3)
    output.close()
    odometry = reader.of_type("ODOMETRY")
    assert len(odometry) == 30
    assert {m.frame_id for m in odometry} == {mavlink2.MAV_FRAME_LOCAL_FRD}
    assert {m.child_frame_id for m in odometry} == {mavlink2.MAV_FRAME_BODY_FRD}
    assert {m.estimator_type for m in odometry} == {mavlink2.MAV_ESTIMATOR_TYPE_VIO}
    times = np.array([m.time_usec for m in odometry])
    assert np.all(np.diff(times) > 0)
    np.testing.assert_allclose(np.diff(times), FRAME_NS / 1000, atol=1)
    assert odometry[3].x == pytest.approx(0.3) and odometry[3].quality == 80
    assert odometry[0].pose_covariance[0] == pytest.approx(0.01)
    assert all(m.get_header().mlen == len(m.get_msgbuf()) - 12 for m in odometry)  # v2 header + checksum
    assert all(m.get_msgbuf()[0] == 0xFD for m in reader.messages)  # MAVLink 2 magic only
    heartbeats = reader.of_type("HEARTBEAT")
    assert heartbeats and heartbeats[0].type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert {m.get_srcComponent() for m in reader.messages} == {197}
    assert output.latency.summary().count == 30


def pump_until(reader, name: str, count: int, timeout_s: float = 30.0) -> None:
    """Read until `count` messages `name` arrived: what was sent is waited for, never a fixed time."""
    deadline = time.monotonic() + timeout_s
    while len(reader.of_type(name)) < count and time.monotonic() < deadline:
        reader.pump(0.05)


def test_rate_is_capped_at_50_hz(udp_pair):
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")))
    reader = socket_reader(sock)
    stream(output, 60, period_ns=10_000_000)  # a 100 Hz camera: the cap goes by capture time, not arrival
    output.close()  # sends what is pending
    sent = output.counts.by_message["ODOMETRY"]
    pump_until(reader, "ODOMETRY", sent)
    times = np.array([m.time_usec for m in reader.of_type("ODOMETRY")])
    assert output.counts.dropped_rate == 30 and sent + output.counts.replaced == 30  # every other frame goes
    assert len(times) == sent and np.min(np.diff(times)) >= 18_000


def test_heartbeat_is_1_hz(udp_pair):
    """On a simulated clock: a heartbeat at start, then one each second of it, however late the threads run."""
    sock, port = udp_pair
    now = [100.0]
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")), clock=lambda: now[0])
    reader = socket_reader(sock)
    pump_until(reader, "HEARTBEAT", 1)
    steps = [(100.5, 1), (101.0, 2), (101.9, 2), (102.0, 3), (103.5, 4)]  # simulated time, heartbeats by then
    for seq, (t, heartbeats) in enumerate(steps):
        now[0] = t
        output.submit(make_sample(seq, round(t * 1e9)))  # wakes the sender, which reads the clock
        pump_until(reader, "ODOMETRY", seq + 1)
        pump_until(reader, "HEARTBEAT", heartbeats)
        reader.pump(0.1)
        assert len(reader.of_type("HEARTBEAT")) == heartbeats, t
    output.close()


def test_flight_controller_side_timesync_attitude_sysid_and_origin(udp_pair):
    sock, port = udp_pair
    origin = GpsOrigin(47.397742, 8.545594, 488.0)
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}"), gps_origin=origin))
    sock.settimeout(2.0)
    _, our_address = sock.recvfrom(65535)  # our first heartbeat: the FC answers where it came from
    reader = socket_reader(sock)
    fc = flight_controller_packets(system=7)
    heartbeat = fc.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)
    sock.sendto(heartbeat.pack(fc), our_address)
    sock.sendto(fc.attitude_encode(1000, 0.1, -0.2, 1.5, 0, 0, 0).pack(fc), our_address)
    sock.sendto(fc.timesync_encode(0, 123_456).pack(fc), our_address)
    reader.pump(1.3)
    assert output.state.target_system == 7
    assert output.state.attitude.roll_rad == pytest.approx(0.1) and output.state.attitude.pitch_rad == pytest.approx(
        -0.2
    )
    replies = [m for m in reader.of_type("TIMESYNC") if m.ts1 == 123_456]
    assert replies and replies[0].tc1 > 0
    origins = reader.of_type("SET_GPS_GLOBAL_ORIGIN")
    assert origins and origins[-1].target_system == 7 and origins[-1].latitude == 473977420
    output.submit(make_sample(0, time.monotonic_ns()))
    reader.pump(0.2)
    assert reader.of_type("ODOMETRY")[-1].get_srcSystem() == 7  # we joined the vehicle's system
    sock.sendto(fc.gps_global_origin_encode(473977420, 85455940, 488000).pack(fc), our_address)
    reader.pump(0.3)
    count = len(reader.of_type("SET_GPS_GLOBAL_ORIGIN"))
    reader.pump(1.2)
    output.close()
    assert len(reader.of_type("SET_GPS_GLOBAL_ORIGIN")) == count  # echoed: no more requests


def test_vision_messages_for_older_firmware(udp_pair):
    sock, port = udp_pair
    config = MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}"), messages="vision")
    output = MavlinkOutput(config)
    reader = socket_reader(sock)
    stream(output, 5)
    reader.pump(0.3)
    output.close()
    positions, speeds = reader.of_type("VISION_POSITION_ESTIMATE"), reader.of_type("VISION_SPEED_ESTIMATE")
    assert len(positions) == len(speeds) == 5 and not reader.of_type("ODOMETRY")
    assert positions[2].x == pytest.approx(0.2) and positions[2].roll == pytest.approx(0.0)
    assert speeds[0].x == pytest.approx(3.0) and speeds[0].y == pytest.approx(-1.5)


def test_serial_over_a_pty_pair():
    master, slave = os.openpty()
    try:
        output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"{os.ttyname(slave)}:921600")))
        reader = fd_reader(master)
        stream(output, 10)
        reader.pump(0.3)
        output.close()
    finally:
        os.close(master)
        os.close(slave)
    odometry = reader.of_type("ODOMETRY")
    assert len(odometry) == 10
    assert [m.time_usec for m in odometry] == sorted(m.time_usec for m in odometry)
    assert reader.of_type("HEARTBEAT")


def test_missing_serial_port_warns_and_keeps_running(capsys, channel):
    output = MavlinkOutput(MavlinkConfig(parse_endpoint("/dev/ttyVISTA_absent:57600")))
    stream(output, 3)
    time.sleep(0.1)
    output.close()
    assert not output.link.is_up
    err = capsys.readouterr().err
    assert err.count("warning: mavlink: cannot open /dev/ttyVISTA_absent:57600") == 1
    assert output.latency.summary().count == 0


def test_unplugged_serial_port_is_reopened(capsys, channel):
    master, slave = os.openpty()
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"{os.ttyname(slave)}:921600")))
    output.link._fail(output.link._transport, OSError("device disconnected"))  # what an unplug raises
    assert not output.link.is_up
    deadline = time.monotonic() + 30
    while not output.link.is_up and time.monotonic() < deadline:  # reopened after its retry second: waited for
        time.sleep(0.05)
    assert output.link.is_up
    reader = fd_reader(master)
    stream(output, 3)
    reader.pump(0.3)
    output.close()
    os.close(master)
    os.close(slave)
    assert "failed (device disconnected)" in capsys.readouterr().err
    assert len(reader.of_type("ODOMETRY")) >= 2


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("/dev/ttyUSB0:921600", "serial"),
        ("/dev/ttyACM0", "serial"),
        ("udpout:10.0.0.2:14550", "udpout"),
        ("udpin::14550", "udpin"),
        ("tcp:127.0.0.1:5760", "tcp"),
        ("tcpin:0.0.0.0:5770", "tcpin"),
    ],
)
def test_endpoint_parsing(text, kind):
    assert parse_endpoint(text).kind == kind


@pytest.mark.parametrize("text", ["udpout:host", "udpout:host:99999", "/dev/ttyUSB0:fast", "tcp:1.2.3.4", "tcpin::0"])
def test_bad_endpoints_are_link_errors(text):
    with pytest.raises(LinkError, match="use /dev/ttyUSB0:921600"):
        parse_endpoint(text)


def connect_as_flight_controller(sock, *, system=7, component=1, autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA):
    """Wait for our first heartbeat, answer with the vehicle's; returns (encoder, our address)."""
    sock.settimeout(2.0)
    _, our_address = sock.recvfrom(65535)
    fc = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    sock.sendto(fc.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, autopilot, 0, 0, 4).pack(fc), our_address)
    return fc, our_address


@pytest.mark.parametrize(
    ("component", "vehicle_type", "autopilot", "taken"),
    [
        (1, mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, True),
        (1, mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_PX4, True),
        (mavlink2.MAV_COMP_ID_CAMERA, mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, False),
        (mavlink2.MAV_COMP_ID_GIMBAL, mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, False),
        (1, mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, False),
        (1, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, False),
    ],
)
def test_only_the_autopilot_component_is_the_flight_controller(component, vehicle_type, autopilot, taken):
    fc = mavlink2.MAVLink(None, srcSystem=9, srcComponent=component)
    heartbeat = fc.heartbeat_encode(vehicle_type, autopilot, 0, 0, 4)
    heartbeat.pack(fc)
    assert mavlink.is_flight_controller(heartbeat) is taken


def test_a_camera_heartbeat_does_not_steal_the_target(udp_pair):
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")))
    _, address = connect_as_flight_controller(sock, system=7)
    camera = mavlink2.MAVLink(None, srcSystem=8, srcComponent=mavlink2.MAV_COMP_ID_CAMERA)
    beat = camera.heartbeat_encode(mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)
    sock.sendto(beat.pack(camera), address)
    socket_reader(sock).pump(0.3)
    output.close()
    assert output.state.target_system == 7
    assert output.state.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA


def test_timesync_reply_is_addressed_to_the_requester(udp_pair):
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")))
    fc, address = connect_as_flight_controller(sock, system=7, component=1)
    reader = socket_reader(sock)
    sock.sendto(fc.timesync_encode(0, 987_654).pack(fc), address)
    reader.pump(0.4)
    output.close()
    replies = [m for m in reader.of_type("TIMESYNC") if m.ts1 == 987_654]
    assert len(replies) == 1 and replies[0].tc1 > 0
    payload = replies[0].get_msgbuf()[10:-2]  # MAVLink 2 as sent: 10-byte header, 2-byte checksum
    assert payload[16:18] == bytes([7, 1])  # target_system, target_component extension fields


def test_attitude_and_distance_sensor_are_requested_until_they_arrive(udp_pair, monkeypatch):
    monkeypatch.setattr(mavlink, "HEARTBEAT_PERIOD_S", 0.1)
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")))
    fc, address = connect_as_flight_controller(sock, system=7)
    reader = socket_reader(sock)

    def interval_requests() -> list:
        commands = reader.of_type("COMMAND_LONG")
        return [m for m in commands if m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL]

    end = time.monotonic() + 1.5
    while time.monotonic() < end:  # the FC streams ATTITUDE once asked; it has no rangefinder
        if any(m.param1 == mavlink2.MAVLINK_MSG_ID_ATTITUDE for m in interval_requests()):
            sock.sendto(fc.attitude_encode(1000, 0.05, 0.0, 0.0, 0, 0, 0).pack(fc), address)
        reader.pump(0.05)
    output.close()
    requests = interval_requests()
    assert {(m.target_system, m.target_component) for m in requests} == {(7, 1)}
    attitude = [m for m in requests if m.param1 == mavlink2.MAVLINK_MSG_ID_ATTITUDE]
    distance = [m for m in requests if m.param1 == mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR]
    assert len(attitude) == 1 and attitude[0].param2 == pytest.approx(100_000)  # 10 Hz, then it arrived
    assert len(distance) == mavlink.REQUEST_TRIES  # asked again and again, then given up
    assert output.state.attitude.roll_rad == pytest.approx(0.05)


def test_vision_messages_skip_lost_frames(udp_pair):
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}"), messages="vision"))
    reader = socket_reader(sock)
    start = time.monotonic_ns()
    for seq in range(6):
        output.submit(make_sample(seq, start + seq * FRAME_NS, quality=-1 if seq in (2, 3) else 80))
        time.sleep(FRAME_NS * 1e-9)
    reader.pump(0.3)
    output.close()
    sent = [round(m.x, 3) for m in reader.of_type("VISION_POSITION_ESTIMATE")]
    assert sent == [0.0, 0.1, 0.4, 0.5]
    assert len(reader.of_type("VISION_SPEED_ESTIMATE")) == 4
    assert output.counts.skipped_lost == 2


def test_px4_gets_odometry_even_in_vision_mode(udp_pair, capsys, channel):
    sock, port = udp_pair
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}"), messages="vision"))
    connect_as_flight_controller(sock, autopilot=mavlink2.MAV_AUTOPILOT_PX4)
    reader = socket_reader(sock)
    reader.pump(0.2)
    stream(output, 5)
    reader.pump(0.3)
    output.close()
    odometry = reader.of_type("ODOMETRY")
    assert len(odometry) == 5 and odometry[0].vx == pytest.approx(3.0)
    assert not reader.of_type("VISION_SPEED_ESTIMATE") and not reader.of_type("VISION_POSITION_ESTIMATE")
    assert capsys.readouterr().err.count("PX4 has no VISION_SPEED_ESTIMATE handler") == 1


def test_tcp_client_link_reconnects_after_the_server_drops_it():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"tcp:127.0.0.1:{port}")))
    server.settimeout(2.0)
    first, _ = server.accept()
    first.close()  # the autopilot rebooted
    second, _ = server.accept()  # we came back within the retry period
    reader = socket_reader(second)
    stream(output, 5)
    reader.pump(0.3)
    output.close()
    second.close()
    server.close()
    assert len(reader.of_type("ODOMETRY")) == 5
    assert output.link.outages == 1


def test_tcpin_link_serves_the_flight_controller_that_connects():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"tcpin:127.0.0.1:{port}")))
    client = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    fc = flight_controller_packets(system=5)
    beat = fc.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4)
    client.sendall(beat.pack(fc))
    reader = socket_reader(client)
    reader.pump(1.2)
    output.close()
    client.close()
    assert output.state.target_system == 5
    assert reader.of_type("HEARTBEAT") and reader.of_type("HEARTBEAT")[0].get_srcSystem() == 5
