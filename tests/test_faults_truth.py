"""The summaries tell the truth on every path, and a late signal never kills: the real script (issue 20).

A bad ground-truth file costs a finished replay its accuracy only; a keyframe process killed
in its final PGO is named in `live_summary.json`; a stop signal just after the last phase ends
in the run's exit code (0, or 130 after SIGINT), not the signal's default action.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from fault_harness import SAMPLE, Run, assert_one_line_error, check_run_folder, short_tum, strict_json
from test_faults_live import _keyframe_process, check_live_folder, live_run

FRAMES = 24
BARRAGE_S = 0.001  # between the late signals: dense enough to land in every part of the exit


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def test_a_nan_in_the_ground_truth_costs_the_accuracy_only(tmp_path: Path) -> None:
    tum = short_tum(tmp_path / "tum", FRAMES)
    lines = (SAMPLE / "groundtruth.txt").read_text().splitlines()
    rows = [number for number, line in enumerate(lines) if line.strip() and not line.startswith("#")]
    fields = lines[rows[3]].split()
    lines[rows[3]] = " ".join([fields[0], "nan", *fields[2:]])
    (tum / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    run = live_run(tum, tmp_path / "out")
    assert run.finish() == 0, run.stderr
    assert "frames tracked" in run.stderr  # the final lines are printed
    warnings = [line for line in run.lines if "no accuracy" in line]
    assert len(warnings) == 1 and "groundtruth.txt" in warnings[0] and "NaN" in warnings[0]
    live, _ = check_live_folder(tmp_path / "out")
    assert live["keyframe_process"] is not None  # the final summary, not the provisional one
    assert "NaN" in live["accuracy"]["error"]


def test_a_keyframe_process_killed_in_its_final_pgo_is_in_the_summary(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    run = live_run(tum, out, hold="final-pgo")
    run.wait_for_phase("final-pgo")
    os.kill(_keyframe_process(run.process.pid), signal.SIGKILL)  # what the out-of-memory killer does
    run.send(signal.SIGTERM)  # lets the held phase go on
    assert run.finish() == 2, run.stderr
    assert_one_line_error(run, "the keyframe process died (killed by SIGKILL")
    live = strict_json(out / "live_summary.json")
    assert "killed by SIGKILL" in live["keyframe_process_error"]
    assert live["stopped_by"] == "end of input" and live["frames"] > 0


@pytest.mark.parametrize(("number", "codes"), [(signal.SIGTERM, {0}), (signal.SIGINT, {0, 130})])
def test_a_stop_signal_after_the_last_phase_never_kills(tum: Path, tmp_path: Path, number, codes) -> None:
    run = Run("vista-edge", "--tum", str(tum), "-o", str(tmp_path / "out"), "--config", "tumrgbd")
    run.wait_for_phase("done")
    sent = 0
    while run.process.poll() is None:
        try:
            run.send(number)
        except ProcessLookupError:
            break
        sent += 1
        time.sleep(BARRAGE_S)
    assert sent > 0 and run.finish() in codes, (run.process.returncode, run.stderr)
    check_run_folder(tmp_path / "out")
