"""A bad frame is a bad frame, not a lost flight: through the real `vista-edge` script (issue 20).

An empty, undecodable, truncated or too small image is skipped with one warning naming the
file and counted in the summaries; more than `MAX_BAD_SHARE` of the frames bad ends the run as
a stop does: everything computed is written, then one error line, exit 2.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from fault_harness import Run, assert_one_line_error, check_run_folder, short_tum, strict_json
from test_faults_live import check_live_folder, live_run

from runtime.sources.recorded import MAX_BAD_SHARE

FRAMES = 12
BAD_AT = 8


def _frame_paths(folder: Path) -> list[Path]:
    return [folder / line.split()[1] for line in (folder / "rgb.txt").read_text().splitlines() if line.strip()]


def _spoil(path: Path, how: str) -> None:
    if how == "empty":
        path.write_bytes(b"")
    elif how == "1x1":
        cv2.imwrite(str(path.with_suffix(".png")), np.zeros((1, 1, 3), np.uint8))
        path.write_bytes(path.with_suffix(".png").read_bytes())  # a PNG under the listed .jpg name
        path.with_suffix(".png").unlink()
    elif how == "truncated JPEG":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])  # libjpeg decodes this with only a stderr note
    else:  # garbage
        path.write_bytes(b"not an image at all")


def _recorded(tum: Path, out: Path) -> Run:
    run = Run("vista-edge", "--tum", str(tum), "-o", str(out), "--config", "tumrgbd")
    run.finish()
    return run


@pytest.mark.parametrize("how", ["empty", "1x1", "truncated JPEG", pytest.param("garbage", marks=pytest.mark.slow)])
def test_one_bad_frame_is_skipped_named_and_counted(tmp_path: Path, how: str) -> None:
    tum = short_tum(tmp_path / "tum", FRAMES)
    bad = _frame_paths(tum)[BAD_AT]
    _spoil(bad, how)
    run = _recorded(tum, tmp_path / "out")
    assert run.process.returncode == 0, run.stderr
    warnings = [line for line in run.lines if "bad frame" in line and "warning" in line]
    assert len(warnings) == 1 and str(bad) in warnings[0], run.stderr
    assert "Premature end of JPEG" not in run.stderr and "Traceback" not in run.stderr
    summary = check_run_folder(tmp_path / "out")
    assert summary["frames"] == FRAMES - 1 and summary["bad_frames"] == 1
    assert summary["bad_frame_files"] == [str(bad)] and summary["stopped_by"] == "end of input"
    assert "1 bad frame skipped" in run.stderr


def test_too_many_bad_frames_end_the_run_as_a_stop(tmp_path: Path) -> None:
    tum = short_tum(tmp_path / "tum", FRAMES)
    paths = _frame_paths(tum)
    allowed = int(MAX_BAD_SHARE * FRAMES)
    for path in paths[4 : 4 + allowed + 1]:
        _spoil(path, "empty")
    run = _recorded(tum, tmp_path / "out")
    assert_one_line_error(run, f"are bad (more than {MAX_BAD_SHARE:.0%}")
    summary = check_run_folder(tmp_path / "out")  # what was computed is written, complete
    assert summary["frames"] == 4 and summary["bad_frames"] == allowed + 1
    assert summary["stopped_by"] == "too many bad frames"


def test_a_run_where_every_frame_is_bad_writes_an_empty_complete_folder(tmp_path: Path) -> None:
    tum = short_tum(tmp_path / "tum", FRAMES)
    for path in _frame_paths(tum):
        _spoil(path, "garbage")
    run = _recorded(tum, tmp_path / "out")
    assert_one_line_error(run, "are bad")
    summary = check_run_folder(tmp_path / "out")
    assert summary["frames"] == 0 and summary["keyframes"] == 0


def test_a_live_replay_skips_a_bad_frame_and_keeps_the_map(tmp_path: Path) -> None:
    tum = short_tum(tmp_path / "tum", 24)
    bad = _frame_paths(tum)[20]
    _spoil(bad, "1x1")
    run = live_run(tum, tmp_path / "out")
    assert run.finish() == 0, run.stderr
    assert sum(str(bad) in line for line in run.lines) == 1
    live, summary = check_live_folder(tmp_path / "out")
    assert live["bad_frames"] == 1 and live["bad_frame_files"] == [str(bad)] and live["frames"] > 0
    assert summary["keyframes"] > 0
    assert strict_json(tmp_path / "out" / "live_summary.json")["stopped_by"] == "end of input"
