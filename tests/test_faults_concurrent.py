"""Two runs and one `-o`, through the real scripts (issue 20).

A run holds its output folder (and its staging folders) locked until it ends. A second run
into the same folder is refused with one line before it touches anything, even with
`--overwrite`, and the first one ends complete; a killed run's leftovers go with the next run.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from fault_harness import Run, assert_no_temporaries, assert_one_line_error, check_run_folder, short_tum
from test_faults_live import check_live_folder, live_run

FRAMES = 24


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def _recorded(tum: Path, out: Path, *extra: str, hold: str = "") -> Run:
    return Run("vista-edge", "--tum", str(tum), "-o", str(out), "--config", "tumrgbd", *extra, hold=hold)


def _everything_in(folder: Path) -> dict[str, bytes | None]:
    """Every path under `folder` (hidden staging folders included), with the bytes of the staged files
    (the live poses are the first run's to append to while it waits)."""
    return {
        str(path.relative_to(folder)): path.read_bytes() if path.is_file() and ".vista-staging-" in str(path) else None
        for path in sorted(folder.rglob("*"))
    }


@pytest.mark.parametrize("first_kind", ["recorded", "live"])
def test_a_second_run_is_refused_untouched_and_the_first_ends_complete(
    tum: Path, tmp_path: Path, first_kind: str
) -> None:
    out = tmp_path / "out"
    first = _recorded(tum, out, hold="frames") if first_kind == "recorded" else live_run(tum, out, hold="frames")
    first.wait_for_phase("frames")
    before = _everything_in(out)
    if first_kind == "live":  # the keyframe process's retired keyframes live in a staging folder there
        assert any(name.startswith(".vista-staging-keyframes-") for name in os.listdir(out))
    for extra in ((), ("--overwrite",)):
        second = _recorded(tum, out, *extra)
        second.finish()
        assert_one_line_error(second, f"another run (pid {first.process.pid}) is writing there")
        assert "phase: model" not in second.stderr
        assert _everything_in(out) == before
    first.send(signal.SIGTERM)
    assert first.finish() == 0, first.stderr
    assert "Traceback" not in first.stderr
    if first_kind == "recorded":
        assert check_run_folder(out)["stopped_by"] == "SIGTERM"
    else:
        live, _ = check_live_folder(out)
        assert live["stopped_by"] == "SIGTERM" and live["keyframe_process_error"] is None


def test_two_runs_started_together_leave_one_complete_run(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    runs = [_recorded(tum, out), _recorded(tum, out)]
    codes = sorted(run.finish() for run in runs)
    assert codes == [0, 2], [run.stderr for run in runs]
    refused = next(run for run in runs if run.process.returncode == 2)
    assert_one_line_error(refused, "-o")
    assert "another run" in refused.stderr or "holds an earlier run" in refused.stderr
    assert check_run_folder(out)["frames"] == FRAMES


def test_a_killed_run_s_staging_goes_with_the_next_run(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    killed = live_run(tum, out, hold="frames")
    killed.wait_for_phase("frames")
    os.killpg(killed.process.pid, signal.SIGKILL)  # parent and keyframe process: nobody cleans up
    killed.process.wait(10)
    killed.finish()
    assert any(name.startswith(".vista-staging-") for name in os.listdir(out))
    run = _recorded(tum, out, "--overwrite")
    assert run.finish() == 0, run.stderr
    assert check_run_folder(out)["frames"] == FRAMES
    assert_no_temporaries(out)
