"""`-o` on a mount point, through a symlink, with a long name, through the real scripts (issue 20).

A robot writes to an SD card, a USB stick or a docker volume: the output folder is a mount
point. The run stages on the target's own file system and publishes without renaming the
folder, so all of these end with a complete folder; what would fail at the end (a read-only
mount, a file-size limit) fails before the model loads.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from fault_harness import (
    ALL_FILES,
    LARGE_FILES,
    assert_no_temporaries,
    assert_one_line_error,
    check_run_folder,
    file_size_limit,
    run_to_end,
    short_tum,
    tmpfs,
)
from test_faults_export import EXPORT_FILES
from test_faults_live import check_live_folder, live_run

FRAMES = 12
LONG_NAME = "r" * 245  # the old staging name added ~24 characters: past the 255 a name may have


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def _run(tum: Path, out: Path, **kwargs):
    return run_to_end("vista-edge", "--tum", str(tum), "-o", str(out), "--config", "tumrgbd", **kwargs)


def test_a_recorded_run_into_a_mount_point_is_complete(tum: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "card") as card:
        run = _run(tum, card)
        assert run.process.returncode == 0, run.stderr
        assert check_run_folder(card)["frames"] == FRAMES
        assert os.path.ismount(card)


def test_a_live_run_into_a_mount_point_is_complete(tum: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "card") as card:
        run = live_run(tum, card)
        assert run.finish() == 0, run.stderr
        live, summary = check_live_folder(card)
        assert live["frames"] > 0 and summary["keyframes"] > 0


def test_an_export_into_a_mount_point_is_complete(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "card") as card:
        run = run_to_end("vista-export", "--tiny", "--no-verify", "-o", str(card))
        assert run.process.returncode == 0, run.stderr
        assert sorted(entry.name for entry in card.iterdir()) == EXPORT_FILES
        assert_no_temporaries(card)


@pytest.mark.parametrize("shape", ["symlink", "symlink to a mount point", "dangling symlink", "long name"])
def test_a_linked_or_long_output_folder_is_complete(tum: Path, tmp_path: Path, shape: str) -> None:
    out = tmp_path / "link"
    if shape == "long name":
        out = real = tmp_path / LONG_NAME
    elif shape == "symlink to a mount point":
        real = tmp_path / "card"
        out.symlink_to(real)
    else:
        real = tmp_path / "real"
        if shape == "symlink":
            real.mkdir()
        out.symlink_to(real)
    if shape == "symlink to a mount point":
        with tmpfs(real):
            run = _run(tum, out)
            assert run.process.returncode == 0, run.stderr
            check_run_folder(real)
    else:
        run = _run(tum, out)
        assert run.process.returncode == 0, run.stderr
        check_run_folder(real)
    assert out.is_symlink() == (shape != "long name")


def test_a_full_card_names_its_own_free_space(tum: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "card", "size=1m") as card:
        run = _run(tum, card)
        assert_one_line_error(run, "could not write")
        error = next(line for line in run.lines if "error" in line)
        assert "No space left on device" in error and "MiB free on that file system" in error, error
        assert "requested and" not in error  # NumPy's short-write text names no cause
        missing = [name for name in LARGE_FILES if name in error.split(" in ")[0]]
        assert missing, error
        check_run_folder(card, expected=tuple(name for name in ALL_FILES if name not in missing))


def test_a_read_only_mount_point_is_refused_before_the_model(tum: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "ro", "ro,size=64m") as read_only:
        run = _run(tum, read_only)
        assert_one_line_error(run, "read-only")
        assert "phase: model" not in run.stderr


def test_a_file_size_limit_is_refused_before_the_model_and_named(tum: Path, tmp_path: Path) -> None:
    run = _run(tum, tmp_path / "out", preexec_fn=file_size_limit(0))
    assert_one_line_error(run, "file size limit")
    assert "phase: model" not in run.stderr and "free some space" not in run.stderr
    assert not (tmp_path / "out").exists()
