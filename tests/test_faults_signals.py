"""Stops at every phase of a recorded run, through the real `vista-edge` script (issue 10).

Each signal is sent when the run announces (and holds at) a phase, never after a sleep. Every
stop must end with a complete output folder, exit 130 after SIGINT and 0 after SIGTERM or
SIGHUP, no temporary file and no process left behind.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
from fault_harness import Run, check_run_folder, short_tum

FRAMES = 24
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 0, signal.SIGHUP: 0}


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def _stopped_run(tum: Path, out: Path, phase: str, number: signal.Signals) -> tuple[Run, int]:
    run = Run("vista-edge", "--tum", str(tum), "-o", str(out), "--config", "tumrgbd", hold=phase)
    run.wait_for_phase(phase)
    run.send(number)
    return run, run.finish()


@pytest.mark.parametrize(
    ("phase", "number"),
    [
        ("start", signal.SIGINT),  # before any heavy import: once swallowed by importlib
        pytest.param("start", signal.SIGTERM, marks=pytest.mark.slow),
        pytest.param("model", signal.SIGTERM, marks=pytest.mark.slow),  # while the model loads
        pytest.param("frames", signal.SIGINT, marks=pytest.mark.slow),  # mid-run, after the first frame
        ("frames", signal.SIGTERM),  # what batch systems and containers send
        pytest.param("frames", signal.SIGHUP, marks=pytest.mark.slow),  # the terminal went away
    ],
)
def test_a_stop_writes_everything_computed_so_far(tum: Path, tmp_path: Path, phase: str, number) -> None:
    out = tmp_path / "out"
    run, code = _stopped_run(tum, out, phase, number)
    assert code == EXIT[number], run.stderr
    summary = check_run_folder(out)
    assert summary["interrupted"] and summary["stopped_by"] == number.name
    assert summary["frames"] == (1 if phase == "frames" else 0)
    assert "Traceback" not in run.stderr


@pytest.mark.parametrize("number", [pytest.param(signal.SIGINT, marks=pytest.mark.slow), signal.SIGTERM])
def test_a_stop_while_writing_still_leaves_complete_files(tum: Path, tmp_path: Path, number) -> None:
    out = tmp_path / "out"
    run, code = _stopped_run(tum, out, "write", number)
    assert code == EXIT[number], run.stderr
    summary = check_run_folder(out)
    assert summary["frames"] == FRAMES and summary["stopped_by"] == "end of input"


@pytest.mark.parametrize("first", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_a_second_signal_abandons_the_final_pgo_and_still_writes(tum: Path, tmp_path: Path, first) -> None:
    out = tmp_path / "out"
    run = Run("vista-edge", "--tum", str(tum), "-o", str(out), "--config", "tumrgbd", hold="frames,final-pgo")
    run.wait_for_phase("frames")
    run.send(first)
    run.wait_for_phase("final-pgo")
    run.send(signal.SIGINT)
    assert run.finish() == EXIT[first], run.stderr
    assert "final PGO abandoned" in run.stderr
    summary = check_run_folder(out)
    assert summary["final_pgo_abandoned"] and summary["stopped_by"] == first.name


@pytest.mark.slow
def test_the_end_of_input_is_exit_0_with_every_frame(tum: Path, tmp_path: Path) -> None:
    run = Run("vista-edge", "--tum", str(tum), "-o", str(tmp_path / "out"), "--config", "tumrgbd")
    assert run.finish() == 0, run.stderr
    summary = check_run_folder(tmp_path / "out")
    assert summary["frames"] == FRAMES and not summary["interrupted"] and not summary["final_pgo_abandoned"]
