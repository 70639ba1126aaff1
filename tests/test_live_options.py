"""Live options through the real run parser: combinations, the unscaled refusal, dispatch."""

from __future__ import annotations

import pytest

from runtime.cli.live_options import live_options, wants_live
from runtime.cli.run import build_parser
from vista_edge.errors import ConfigError


def parse(*argv: str):
    return build_parser().parse_args(list(argv))


def test_camera_or_link_asks_for_live_mode():
    assert wants_live(parse("--camera", "/dev/video0"))
    assert wants_live(parse("--video", "a.mp4", "--realtime"))
    assert wants_live(parse("--tum", "d", "--udp-json", "127.0.0.1:9870"))
    assert not wants_live(parse("--tum", "d"))


def test_full_options():
    options = live_options(
        parse(
            "--camera",
            "oak",
            "--mavlink",
            "udpout:127.0.0.1:14550",
            "--camera-size",
            "320x240",
            "--gps-origin",
            "47.1,8.5,400",
        )
    )
    assert options.is_oak and options.has_scale_source and (options.width, options.height) == (320, 240)
    assert options.gps_origin == (47.1, 8.5, 400.0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--camera", "0", "--video", "a.mp4"), "not both"),
        (("--mavlink", "udpout:1.2.3.4:5"), "no input"),
        (("--video", "a.mp4", "--udp-json", "h:1"), "needs --realtime"),
        (("--camera", "0", "--realtime"), "drop --realtime"),
        (("--camera", "0", "--camera-size", "big"), "WIDTHxHEIGHT"),
        (("--camera", "0", "--scale", "-1"), "positive"),
        (("--camera", "0", "--rangefinder-scale"), "needs --mavlink"),
        (("--camera", "0", "--gps-origin", "95,0,0"), "off the globe"),
    ],
)
def test_bad_combinations_are_config_errors(argv, message):
    with pytest.raises(ConfigError, match=message):
        live_options(parse(*argv))


def test_streaming_unscaled_to_a_flight_controller_is_refused_with_the_reason():
    with pytest.raises(ConfigError, match=r"no metric scale.*--allow-unscaled"):
        live_options(parse("--camera", "/dev/video0", "--mavlink", "/dev/ttyUSB0:921600"))
    assert live_options(parse("--camera", "/dev/video0", "--mavlink", "/dev/ttyUSB0", "--allow-unscaled"))
    assert live_options(parse("--camera", "/dev/video0", "--mavlink", "/dev/ttyUSB0", "--scale", "0.8"))
    assert live_options(parse("--camera", "/dev/video0", "--udp-json", "127.0.0.1:9870"))  # not an EKF
