"""`--frontend triton://HOST:PORT?…` parsing: the options, and one ConfigError line for each bad form."""

from __future__ import annotations

import pytest

from runtime.triton.address import TritonAddress, is_remote, parse_address
from vista_edge.errors import ConfigError


def test_defaults_and_options():
    assert parse_address("triton://10.0.0.5:8001") == TritonAddress("10.0.0.5", 8001, "fp32", 10.0, 1.0)
    address = parse_address("triton://ground:9001?wire=fp16&timeout=2.5&retry=0.5")
    assert (address.wire, address.timeout_s, address.retry_s, str(address)) == (
        "fp16",
        2.5,
        0.5,
        "triton://ground:9001",
    )
    assert parse_address("triton://[::1]:8001").target == "[::1]:8001"
    assert is_remote("triton://a:1") and not is_remote("models/tiny") and not is_remote(None)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("triton://host", "use triton://HOST:PORT"),
        ("grpc://host:8001", "use triton://HOST:PORT"),
        ("triton://host:70000", "use triton://HOST:PORT"),
        ("triton://host:8001/models", "use triton://HOST:PORT"),
        ("triton://host:8001?wire=int8", "wire must be fp32 or fp16"),
        ("triton://host:8001?timeout=-1", "timeout must be a positive number"),
        ("triton://host:8001?retry=soon", "retry must be a positive number"),
        ("triton://host:8001?wires=fp16", "unknown option 'wires'"),
    ],
)
def test_a_bad_address_is_one_line_naming_the_form(text, message):
    with pytest.raises(ConfigError, match=message) as caught:
        parse_address(text)
    assert "\n" not in str(caught.value)


def test_frontend_and_frontend_factory_together_is_one_line():
    from runtime.cli.live_config import live_run_config
    from runtime.cli.run import build_parser

    args = build_parser().parse_args(
        ["--camera", "/dev/video0", "--frontend", "triton://a:1", "--frontend-factory", "m:f"]
    )
    with pytest.raises(ConfigError, match="--frontend and --frontend-factory both name the network: keep one"):
        live_run_config(args)
