"""The output folder of a recorded run: checked before the first frame, never mixed, a full disk (issue 10)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from fault_harness import (
    ALL_FILES,
    LARGE_FILES,
    SMALL_FILES,
    assert_one_line_error,
    check_run_folder,
    file_size_limit,
    read_only_folder,
    run_to_end,
    short_tum,
)

from runtime.cli import main
from vista_edge import output_folder

FRAMES = 12


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    folder, clean_up = read_only_folder(tmp_path / "ro")
    yield folder
    clean_up()


def _run(tum: Path, out: Path, *extra: str, **kwargs):
    return run_to_end("vista-edge", "--tum", str(tum), "-o", str(out), "--config", "tumrgbd", *extra, **kwargs)


def _refused_before_the_model(run) -> None:
    assert "phase: model" not in run.stderr, "the check came after the run started"


def test_output_that_is_a_file_is_refused_before_the_run(tum: Path, tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.write_text("not a folder")
    for out in (target, target / "sub"):
        run = _run(tum, out)
        assert_one_line_error(run, "is a file")
        _refused_before_the_model(run)
    assert target.read_text() == "not a folder"


def test_read_only_output_is_refused_before_the_run(tum: Path, read_only: Path) -> None:
    run = _run(tum, read_only / "out")
    assert_one_line_error(run, "cannot write")
    _refused_before_the_model(run)


@pytest.mark.parametrize("case", ["file", "earlier run"])
def test_live_runs_check_the_output_before_they_start(tum: Path, tmp_path: Path, case: str) -> None:
    out = tmp_path / "out"
    if case == "file":
        out.write_text("taken")
    else:
        out.mkdir()
        (out / "live_poses.tum").write_text("# an earlier flight\n")
    live = ("--realtime", "--udp-json", "127.0.0.1:9")
    run = run_to_end("vista-edge", "--tum", str(tum), "-o", str(out), *live)
    assert_one_line_error(run, "is a file" if case == "file" else "--overwrite")
    assert "phase: start" in run.stderr and "tiny random model" not in run.stderr


def test_too_little_free_space_is_refused_before_the_run(tum: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(output_folder.shutil, "disk_usage", lambda _path: type("Usage", (), {"free": 1000})())
    assert main(["--tum", str(tum), "-o", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MiB free" in err[0] and "tiny random model" not in err[0]
    assert not (tmp_path / "out").exists()


def test_an_earlier_run_is_refused_then_replaced_with_overwrite(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _run(tum, out).process.returncode == 0
    (out / "live_poses.tum").write_text("# stale live poses of an earlier live run\n")
    before = (out / "summary.json").read_bytes()
    run = _run(tum, out)
    assert_one_line_error(run, "--overwrite")
    _refused_before_the_model(run)
    assert (out / "summary.json").read_bytes() == before
    assert _run(tum, out, "--overwrite").process.returncode == 0
    check_run_folder(out)  # exactly the new run's files: the stale live_* file is gone


def test_files_that_are_not_a_run_are_refused_without_overwrite(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert_one_line_error(_run(tum, out), "not a vista-edge run")
    assert [entry.name for entry in out.iterdir()] == ["notes.txt"]


def test_overwrite_replaces_only_the_run_s_own_files_and_lists_them(tum: Path, tmp_path: Path) -> None:
    """Issue 20: --overwrite once removed a user's live_videos/, live_notes.txt and .summary.json.bak."""
    out = tmp_path / "out"
    assert _run(tum, out).process.returncode == 0
    (out / "live_poses.tum").write_text("# an earlier live flight\n")
    (out / "live_videos").mkdir()
    (out / "live_videos" / "flight.mp4").write_bytes(b"video")
    (out / "live_notes.txt").write_text("notes")
    (out / ".summary.json.bak").write_text("backup")
    run = _run(tum, out, "--overwrite")
    assert run.process.returncode == 0, run.stderr
    removed = next(line for line in run.lines if "--overwrite: removed" in line)
    assert all(name in removed for name in (*ALL_FILES, "live_poses.tum")), removed
    assert "kept .summary.json.bak, live_notes.txt, live_videos" in removed
    assert (out / "live_videos" / "flight.mp4").read_bytes() == b"video"
    assert (out / "live_notes.txt").read_text() == "notes" and (out / ".summary.json.bak").read_text() == "backup"
    mine = {".summary.json.bak", "live_notes.txt", "live_videos"}
    assert {entry.name for entry in out.iterdir()} == {*ALL_FILES, *mine}
    assert json.loads((out / "summary.json").read_text())["frames"] == FRAMES


def test_a_full_disk_keeps_the_small_files_and_names_the_large_ones(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    run = _run(tum, out, preexec_fn=file_size_limit(256 * 1024))
    assert_one_line_error(run, "could not write")
    error = next(line for line in run.lines if "error" in line)
    assert all(name in error for name in LARGE_FILES) and "(None)" not in error
    summary = check_run_folder(out, expected=tuple(name for name in ALL_FILES if name not in LARGE_FILES))
    assert summary["frames"] == FRAMES
    assert all((out / name).stat().st_size > 0 for name in SMALL_FILES if name != "trajectory_tum.txt")


def test_json_outputs_never_hold_nan() -> None:
    from vista_edge import json_safe

    text = json_safe.dumps({"rate": float("nan"), "nested": [float("inf"), 1.5], "n": 3})
    assert json.loads(text) == {"rate": None, "nested": [None, 1.5], "n": 3}
