"""Messages that name the real problem, through the real entry points (issue 20).

Each bad input is one line and exit 2 naming what is wrong: a file-size limit is not a full
disk, a bad UDP port is not a MAVLink address, a missing --config file does not exist, a
duplicate YAML key is refused, a live run's config error names its file and line, a byte-order
mark is no field.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fault_harness import assert_one_line_error, file_size_limit, run_to_end, short_tum

from runtime.cli import main

FRAMES = 12


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def _one_line(capsys, fragment: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vista-edge: error: ") and fragment in err[0], err
    return err[0]


@pytest.mark.parametrize("port", ["70000", "0", "-5"])
def test_a_bad_udp_json_port_names_the_port(tum: Path, tmp_path: Path, capsys, port: str) -> None:
    argv = ["--tum", str(tum), "--realtime", "--udp-json", f"127.0.0.1:{port}", "-o", str(tmp_path / "out")]
    assert main(argv) == 2
    line = _one_line(capsys, f"bad --udp-json port {port!r}")
    assert "MAVLink" not in line and "udpout" not in line
    assert not (tmp_path / "out").exists()


def test_a_missing_config_file_does_not_exist(tum: Path, tmp_path: Path, capsys) -> None:
    assert main(["--tum", str(tum), "-o", str(tmp_path / "out"), "--config", str(tmp_path / "mine.yaml")]) == 2
    _one_line(capsys, "does not exist")


@pytest.mark.parametrize("live", [False, True])
def test_a_duplicate_yaml_key_is_refused_with_its_line(tum: Path, tmp_path: Path, capsys, live: bool) -> None:
    config = tmp_path / "mine.yaml"
    config.write_text("stride: 3\nflow_thres: 4.0\nstride: 5\n")
    extra = ["--realtime", "--udp-json", "127.0.0.1:9"] if live else []
    assert main(["--tum", str(tum), "-o", str(tmp_path / "out"), "--config", str(config), *extra]) == 2
    _one_line(capsys, f"{config}:3: key 'stride' is given twice")


@pytest.mark.parametrize("live", [False, True])
def test_a_config_error_names_the_file_and_line_in_both_modes(tum: Path, tmp_path: Path, capsys, live: bool) -> None:
    config = tmp_path / "mine.yaml"
    config.write_text("stride: 3\nrel_pose_thres: 7\n")
    extra = ["--realtime", "--udp-json", "127.0.0.1:9"] if live else []
    assert main(["--tum", str(tum), "-o", str(tmp_path / "out"), "--config", str(config), *extra]) == 2
    _one_line(capsys, f"{config}:2: config key 'rel_pose_thres'")


def test_a_byte_order_mark_in_an_eval_file_is_no_field(tmp_path: Path, capsys) -> None:
    data = Path(__file__).parent / "data"
    estimate = tmp_path / "est.txt"
    estimate.write_bytes(b"\xef\xbb\xbf" + (data / "freiburg1_xyz-ORB_kf_mono.txt").read_bytes())
    assert main(["eval", str(data / "freiburg1_xyz-groundtruth.txt"), str(estimate), "--json"]) == 0
    assert "ate_rmse" in capsys.readouterr().out


def test_a_file_size_limit_mid_write_is_named_not_a_full_disk(tum: Path, tmp_path: Path) -> None:
    run = run_to_end(
        "vista-edge", "--tum", str(tum), "-o", str(tmp_path / "out"), preexec_fn=file_size_limit(256 * 1024)
    )
    assert_one_line_error(run, "file size limit")
    assert "free some space" not in run.stderr and "ulimit -f" in run.stderr


def test_a_file_size_limit_during_export_is_named(tmp_path: Path) -> None:
    out = tmp_path / "model"
    run = run_to_end("vista-export", "--tiny", "--no-verify", "-o", str(out), preexec_fn=file_size_limit(256 * 1024))
    assert_one_line_error(run, "file size limit", program="vista-export")
    assert "writable folder" not in run.stderr
    assert not out.exists()
