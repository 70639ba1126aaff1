"""Helpers shared by the live tests: pose samples and a MAVLink 2 reader for sockets and ptys."""

from __future__ import annotations

import os
import select
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from runtime.stream.sample import PoseSample


def make_sample(seq: int, capture_ns: int, *, quality: int = 80, reset_counter: int = 0) -> PoseSample:
    return PoseSample(
        capture_ns=capture_ns,
        seq=seq,
        position_local=np.array([0.1 * seq, -0.05 * seq, 0.01]),
        quat_wxyz_local_body=np.array([1.0, 0.0, 0.0, 0.0]),
        velocity_body=np.array([3.0, -1.5, 0.0]),
        angular_velocity_body=np.zeros(3),
        pose_covariance=np.diag([0.01, 0.01, 0.02, 0.001, 0.001, 0.002]),
        velocity_covariance=np.eye(3) * 0.05,
        quality=quality,
        reset_counter=reset_counter,
        keyframe_id=seq // 5,
        tracked_points=200,
        inliers=150,
    )


class MavReader:
    """Collects MAVLink messages (and their raw first byte, 0xFD for MAVLink 2) from an fd or socket."""

    def __init__(self, read_chunk) -> None:
        self._read_chunk = read_chunk
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.messages: list[mavlink2.MAVLink_message] = []
        self.arrival_s: list[float] = []

    def pump(self, duration_s: float) -> None:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            data = self._read_chunk(max(0.0, min(0.05, end - time.monotonic())))
            if data:
                for message in self._parser.parse_buffer(data) or []:
                    self.messages.append(message)
                    self.arrival_s.append(time.monotonic())

    def of_type(self, name: str) -> list[mavlink2.MAVLink_message]:
        return [m for m in self.messages if m.get_type() == name]


def socket_reader(sock: socket.socket) -> MavReader:
    def read(timeout: float) -> bytes:
        sock.settimeout(max(timeout, 1e-3))
        try:
            return sock.recvfrom(65535)[0]
        except TimeoutError:
            return b""

    return MavReader(read)


def fd_reader(fd: int) -> MavReader:
    def read(timeout: float) -> bytes:
        ready, _, _ = select.select([fd], [], [], timeout)
        return os.read(fd, 4096) if ready else b""

    return MavReader(read)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def flight_controller_packets(system: int = 7) -> mavlink2.MAVLink:
    """A MAVLink encoder that speaks as an ArduPilot flight controller."""
    return mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)
