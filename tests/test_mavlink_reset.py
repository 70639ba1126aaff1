"""reset_counter as a flight controller sees it: a forced relocalisation through stream and link."""

from __future__ import annotations

import socket

import numpy as np
from live_helpers import free_udp_port, socket_reader
from test_live_pose_stream import FRAME_NS, GOOD, LOST, moving

from runtime.outputs.link import parse_endpoint
from runtime.outputs.mavlink import MavlinkConfig, MavlinkOutput
from runtime.stream.pose_stream import PoseStream


def test_relocalisation_increments_reset_counter_on_the_wire():
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{port}")))
        reader = socket_reader(sock)
        stream = PoseStream()
        base = 10**12
        for k in range(40):
            lost = 10 <= k < 25  # half a second without tracking, then a jump: a relocalisation
            pose = None if lost else moving(k)
            if k >= 25:
                pose = pose.copy()
                pose[:3, 3] += [0.5, 0.0, 0.0]
            sample = stream.update(
                pose, LOST if lost else GOOD, capture_ns=base + k * FRAME_NS, seq=k, metric_scale=1.0
            )
            output.submit(sample)
            reader.pump(0.01)
        reader.pump(0.3)
        output.close()
    odometry = reader.of_type("ODOMETRY")
    assert len(odometry) == 40
    assert [m.reset_counter for m in odometry] == [0] * 25 + [1] * 15
    assert [m.quality for m in odometry[10:25]] == [-1] * 15
    assert odometry[24].x == odometry[9].x  # the lost samples hold the last pose
    assert odometry[25].x - odometry[9].x > 0.5  # after the reset the jump is published at once
    assert np.all(np.diff([m.time_usec for m in odometry]) > 0)
