"""deploy/: the systemd unit parses, its ExecStart is a command line vista-edge accepts, the udev names match."""

from __future__ import annotations

import configparser
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from runtime.cli.live_options import live_options, wants_live
from runtime.cli.run import build_parser
from runtime.cli.values import attach_negative_values
from runtime.outputs.link import parse_endpoint

UNIT = REPO / "deploy" / "systemd" / "vista-edge.service"
RULES = REPO / "deploy" / "udev" / "99-vista-edge.rules"


def unit() -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None, strict=True, comment_prefixes=("#", ";"))
    parser.optionxform = str  # systemd keys are case-sensitive
    parser.read_string(UNIT.read_text())
    return parser


def exec_start() -> list[str]:
    return shlex.split(unit()["Service"]["ExecStart"])


def test_the_unit_has_the_keys_a_robot_needs() -> None:
    parsed = unit()
    assert parsed.sections() == ["Unit", "Service", "Install"]
    service = parsed["Service"]
    assert service["Restart"] == "on-failure" and float(service["RestartSec"]) > 0
    assert parsed["Unit"]["StartLimitIntervalSec"] == "0"  # a late camera is retried, never given up on
    assert {"dialout", "video"} <= set(service["SupplementaryGroups"].split())
    assert service["User"] and service["KillSignal"] == "SIGTERM"  # vista-edge's clean stop, exit 0
    assert int(service["TimeoutStopSec"]) >= 30  # the final PGO and the write
    assert parsed["Install"]["WantedBy"] == "multi-user.target"


def test_exec_start_is_a_live_run_vista_edge_accepts() -> None:
    argv = exec_start()
    assert Path(argv[0]).name == "vista-edge"
    args = build_parser().parse_args(attach_negative_values(argv[1:]))  # argparse exits on anything it rejects
    assert wants_live(args)
    options = live_options(args)  # the live options checked together, as a run does
    assert options.camera and options.scale is not None  # streaming to a flight controller needs a scale
    device, _, baud = options.mavlink.rpartition(":")
    assert parse_endpoint(options.mavlink) and device.startswith("/dev/") and int(baud) == 921600
    assert args.overwrite and args.quiet  # a restart replaces the last run's folder; no progress in the journal


def test_logs_and_outputs_go_where_systemd_creates_folders() -> None:
    service = unit()["Service"]
    args = build_parser().parse_args(attach_negative_values(exec_start()[1:]))
    assert Path(args.log_file).parent == Path("/var/log") / service["LogsDirectory"]
    assert Path(args.output).parent == Path("/var/lib") / service["StateDirectory"]
    assert Path(args.model).is_relative_to(service["WorkingDirectory"])


def test_the_udev_rules_give_the_names_the_unit_uses() -> None:
    rules = [line for line in RULES.read_text().splitlines() if line.strip() and not line.startswith("#")]
    pair = re.compile(r'^[A-Z]+(\{[^}]+\})?(==|\+=|=)"[^"]*"$')
    names = set()
    for rule in rules:
        fields = [field.strip() for field in rule.split(",")]
        assert all(pair.match(field) for field in fields), rule
        assert 'TAG+="systemd"' in fields and any(field.startswith("GROUP=") for field in fields)
        names |= {f"/dev/{name}" for name in re.findall(r'SYMLINK\+="([^"]+)"', rule)}
    args = build_parser().parse_args(attach_negative_values(exec_start()[1:]))
    assert {args.camera, args.mavlink.rpartition(":")[0]} == names
    wanted = unit()["Unit"]["Wants"].split()
    assert sorted(wanted) == sorted("dev-" + name[5:].replace("-", "\\x2d") + ".device" for name in names)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verifies_the_unit(tmp_path: Path) -> None:
    """systemd's own parser; the paths of the robot are pointed at this checkout (verify checks ExecStart exists)."""
    text = UNIT.read_text().replace(
        "/opt/vista-edge/.venv/bin/vista-edge", str(Path(sys.executable).parent / "vista-edge")
    )
    text = re.sub(r"(?m)^WorkingDirectory=.*$", f"WorkingDirectory={tmp_path}", text)
    copy = tmp_path / "vista-edge.service"
    copy.write_text(text)
    run = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(copy)], capture_output=True, text=True, timeout=60, check=False
    )
    about_it = [line for line in run.stderr.splitlines() if "vista-edge.service" in line]
    assert run.returncode == 0 and about_it == [], run.stderr
