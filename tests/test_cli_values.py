"""Negative option values (`--gps-origin -35.36,…`) through the real `vista-edge` dispatch and parser."""

from __future__ import annotations

import pytest

from runtime import cli
from runtime.cli.live_options import live_options
from runtime.cli.run import build_parser
from runtime.cli.values import attach_negative_values


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--gps-origin", "-35.36,149.16,584"], ["--gps-origin=-35.36,149.16,584"]),
        (["--camera-mount", "-10,0,0"], ["--camera-mount=-10,0,0"]),
        (["--camera-lever-arm", "-.1,0,-2e-2"], ["--camera-lever-arm=-.1,0,-2e-2"]),
        (["--gps-origin=-35,149,584"], ["--gps-origin=-35,149,584"]),  # already joined
        (["--scale", "-1"], ["--scale=-1"]),  # still refused, by --scale's own check
        (["-q", "-1"], ["-q", "-1"]),  # short options are left alone
        (["--camera", "-x"], ["--camera", "-x"]),  # not a number: an option, as before
        (["--", "-1"], ["--", "-1"]),
    ],
)
def test_negative_values_are_attached_to_their_option(argv, expected):
    assert attach_negative_values(argv) == expected


def test_southern_gps_origin_parses_as_written():
    argv = ["--camera", "oak", "--mavlink", "udpout:127.0.0.1:14550", "--gps-origin", "-35.36,149.16,584"]
    options = live_options(build_parser().parse_args(attach_negative_values(argv)))
    assert options.gps_origin == (-35.36, 149.16, 584.0)


def test_the_entry_point_passes_a_southern_origin_to_the_live_checks(capsys):
    # A bad latitude after a good negative one: the error comes from --gps-origin's own check, not argparse.
    code = cli.main(["--camera", "oak", "--mavlink", "udpout:127.0.0.1:14550", "--gps-origin", "-95.0,149.16,584"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "vista-edge: error: --gps-origin '-95.0,149.16,584' is off the globe: latitude in [-90, 90], "
        "longitude in [-180, 180]"
    ]
