"""A plain UDP JSON pose stream for consumers that do not speak MAVLink.

One datagram per pose, a UTF-8 JSON object (schema `vista-edge/pose/1`):

    {"schema": "vista-edge/pose/1", "seq": 12, "capture_ns": 123456789, "send_ns": 123470000,
     "frame": "local_frd", "child_frame": "body_frd",
     "position_m": [x, y, z], "quat_wxyz": [w, x, y, z],
     "velocity_body_mps": [vx, vy, vz], "angular_velocity_body_radps": [p, q, r],
     "position_std_m": [sx, sy, sz], "rotation_std_rad": [sr, sp, sy],
     "quality": 1..100 or -1 (tracking lost), "reset_counter": 0..255, "keyframe_id": 4,
     "tracked_points": 180, "inliers": 150}

`capture_ns` / `send_ns` are the sender's monotonic clock.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np

from runtime.outputs.latency import LatencyRecorder
from runtime.outputs.link import Endpoint, parse_endpoint
from vista_edge.errors import LinkError

SCHEMA = "vista-edge/pose/1"


def parse_udp_target(text: str) -> Endpoint:
    """`host:port` -> a udpout Endpoint; a clear LinkError otherwise."""
    if text.startswith(("udpout:", "udpin:", "udp:")) or text.count(":") != 1:
        raise LinkError(f"bad --udp-json address {text!r}: use HOST:PORT, e.g. 127.0.0.1:9870")
    port = text.partition(":")[2]
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise LinkError(
            f"bad --udp-json port {port!r} in {text!r}: use HOST:PORT with a port from 1 to 65535, e.g. 127.0.0.1:9870"
        )
    return parse_endpoint(f"udpout:{text}")


def pose_record(sample, send_ns: int) -> dict:
    """The documented JSON object of one pose sample."""
    cov = np.sqrt(np.clip(np.diag(sample.pose_covariance), 0.0, None))
    return {
        "schema": SCHEMA,
        "seq": sample.seq,
        "capture_ns": sample.capture_ns,
        "send_ns": send_ns,
        "frame": "local_frd",
        "child_frame": "body_frd",
        "position_m": [float(v) for v in sample.position_local],
        "quat_wxyz": [float(v) for v in sample.quat_wxyz_local_body],
        "velocity_body_mps": [float(v) for v in sample.velocity_body],
        "angular_velocity_body_radps": [float(v) for v in sample.angular_velocity_body],
        "position_std_m": [float(v) for v in cov[:3]],
        "rotation_std_rad": [float(v) for v in cov[3:]],
        "quality": sample.quality,
        "reset_counter": sample.reset_counter,
        "keyframe_id": sample.keyframe_id,
        "tracked_points": sample.tracked_points,
        "inliers": sample.inliers,
    }


class UdpJsonOutput:
    """Sends each submitted sample as one datagram; unreachable peers are ignored, not raised."""

    label = "udp_json"

    def __init__(self, endpoint: Endpoint) -> None:
        try:
            self._target = (socket.gethostbyname(endpoint.host), endpoint.port)
        except OSError as err:
            raise LinkError(f"cannot resolve --udp-json host {endpoint.host!r} ({err}): give an IP address") from err
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._lock = threading.Lock()
        self.latency = LatencyRecorder()
        self.sent = 0
        self.failed = 0

    def submit(self, sample) -> None:
        send_ns = time.monotonic_ns()
        payload = json.dumps(pose_record(sample, send_ns), separators=(",", ":")).encode()
        with self._lock:
            try:
                self._sock.sendto(payload, self._target)
            except OSError:
                self.failed += 1  # no listener (ICMP refused) or a full buffer: UDP semantics, drop it
                return
            self.sent += 1
        self.latency.record(sample.capture_ns, send_ns)

    def close(self) -> None:
        self._sock.close()
