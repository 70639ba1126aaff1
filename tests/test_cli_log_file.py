"""`--log-file` through the installed script: recorded and live runs, errors, bad paths."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, write_short_tum
from live_helpers import free_udp_port

SCRIPT = str(Path(sys.executable).parent / "vista-edge")
STAMP = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z ")


@pytest.fixture(scope="module")
def short_tum(tmp_path_factory) -> Path:
    return write_short_tum(tmp_path_factory.mktemp("tum"), 10)


def vista_edge(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    return subprocess.run([SCRIPT, *argv], cwd=cwd, capture_output=True, text=True, env=env, timeout=180, check=False)


def logged(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    assert lines and all(STAMP.match(line) for line in lines), lines
    return [STAMP.sub("", line) for line in lines]


def test_a_recorded_run_logs_what_it_prints_with_timestamps(short_tum: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    run = vista_edge("--tum", str(short_tum), "-o", "out", "--config", "tumrgbd", "--log-file", str(log), cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    lines = logged(log)
    assert lines[0].startswith("vista-edge 0.1.0 started") and "--log-file" in lines[0]
    printed = run.stderr.splitlines()  # the terminal still gets everything, unchanged
    assert any("tiny random model" in line for line in printed) and any("-> out/" in line for line in printed)
    assert lines[1:] == printed
    assert not any("\r" in line or "\x1b" in line for line in lines)


def test_a_second_run_appends_and_its_error_line_is_logged(short_tum: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    (tmp_path / "out").write_text("a file, not a folder")
    for _ in range(2):
        run = vista_edge("--tum", str(short_tum), "-o", "out", "--log-file", str(log), cwd=tmp_path)
        assert run.returncode == 2 and "Traceback" not in run.stderr
    lines = logged(log)
    starts = [line for line in lines if " started (pid " in line]
    errors = [line for line in lines if line.startswith("vista-edge: error:")]
    assert len(starts) == 2 and len(errors) == 2 and errors[0] == run.stderr.strip()


@pytest.mark.parametrize("where", ["missing/run.log", "."])
def test_a_bad_log_path_is_one_line_and_exit_2(where: str, short_tum: Path, tmp_path: Path) -> None:
    run = vista_edge("--tum", str(short_tum), "-o", "out", "--log-file", str(tmp_path / where), cwd=tmp_path)
    assert run.returncode == 2
    assert run.stderr.startswith("vista-edge: error: cannot open --log-file") and run.stderr.count("\n") == 1
    assert "choose a writable file" in run.stderr and not (tmp_path / "out").exists()


def test_a_live_run_logs_the_keyframe_process_too(short_tum: Path, tmp_path: Path) -> None:
    """The spawned keyframe process writes to the same descriptors: its warnings reach the file."""
    log = tmp_path / "live.log"
    port = f"127.0.0.1:{free_udp_port()}"
    run = vista_edge(
        "--tum", str(short_tum), "--realtime", "--udp-json", port, "-o", "out", "--log-file", str(log), cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr
    lines = logged(log)
    assert any("tiny random model" in line for line in lines)  # the keyframe process loads the model
    assert any("frames tracked" in line for line in lines) and any("capture-to-send latency" in line for line in lines)


def test_a_line_redrawn_in_place_is_logged_once_as_last_drawn(tmp_path: Path) -> None:
    log = tmp_path / "tee.log"
    code = (
        "import sys; from runtime.cli.log_file import RunLog; log = RunLog(sys.argv[1]).start([]); "
        "sys.stderr.write('\\r[1/3]\\r[2/3]\\r[3/3]\\x1b[K\\n'); sys.stdout.write('done\\npartial'); log.close()"
    )
    run = subprocess.run([sys.executable, "-c", code, str(log)], cwd=REPO, capture_output=True, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stderr == b"\r[1/3]\r[2/3]\r[3/3]\x1b[K\n" and run.stdout == b"done\npartial"  # the terminal's copy
    assert sorted(logged(log)[1:]) == ["[3/3]", "done", "partial"]


def test_a_closed_stdout_is_no_problem(tmp_path: Path) -> None:
    """A daemon may start with descriptor 1 closed: stderr is still copied, nothing crashes."""
    log = tmp_path / "run.log"
    command = f"exec {SCRIPT} --tum {tmp_path / 'missing'} -o out --log-file {log} >&-"
    run = subprocess.run(["sh", "-c", command], cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert logged(log)[-1] == run.stderr.strip() and "error:" in run.stderr
