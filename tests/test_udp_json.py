"""The UDP JSON stream: one documented object per pose, unreachable peers tolerated."""

from __future__ import annotations

import json
import socket
import time

import pytest
from live_helpers import free_udp_port, make_sample

from runtime.outputs.udp_json import SCHEMA, UdpJsonOutput, parse_udp_target
from vista_edge.errors import LinkError


def test_each_pose_is_one_json_datagram():
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as receiver:
        receiver.bind(("127.0.0.1", port))
        receiver.settimeout(1.0)
        output = UdpJsonOutput(parse_udp_target(f"127.0.0.1:{port}"))
        now = time.monotonic_ns()
        for seq in range(3):
            output.submit(make_sample(seq, now + seq * 1000, reset_counter=2))
        records = [json.loads(receiver.recvfrom(65535)[0]) for _ in range(3)]
        output.close()
    assert [r["seq"] for r in records] == [0, 1, 2]
    first = records[1]
    assert first["schema"] == SCHEMA and first["frame"] == "local_frd" and first["child_frame"] == "body_frd"
    assert first["position_m"] == pytest.approx([0.1, -0.05, 0.01])
    assert first["quat_wxyz"] == [1.0, 0.0, 0.0, 0.0]
    assert first["position_std_m"] == pytest.approx([0.1, 0.1, 0.02**0.5])
    assert first["quality"] == 80 and first["reset_counter"] == 2
    assert first["send_ns"] >= first["capture_ns"]
    assert output.latency.summary().count == 3


def test_nobody_listening_is_not_an_error():
    output = UdpJsonOutput(parse_udp_target(f"127.0.0.1:{free_udp_port()}"))
    for seq in range(5):
        output.submit(make_sample(seq, time.monotonic_ns()))
    output.close()
    assert output.sent + output.failed == 5


@pytest.mark.parametrize("text", ["localhost", "udpout:1.2.3.4:5", "1.2.3.4:port"])
def test_bad_targets_are_link_errors(text):
    with pytest.raises(LinkError, match="HOST:PORT"):
        parse_udp_target(text)
