"""`vista_edge.output_folder` and `vista_edge.staging`: the checks before a run, ownership, publishing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vista_edge.errors import OutputError
from vista_edge.output_folder import is_run_file, prepare_output_folder
from vista_edge.staging import STAGING_MARK, FolderLock, publish, remove_stale_staging, staged_folder

HOLD_LOCK = (
    "import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDONLY); fcntl.flock(fd, fcntl.LOCK_EX); "
    "print('held', flush=True); sys.stdin.read()"
)


def _holder(folder: Path) -> subprocess.Popen:
    """Another live process holding `folder`'s lock until its stdin closes."""
    process = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(folder)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert process.stdout is not None and process.stdout.readline().strip() == "held"
    return process


def test_a_new_folder_is_created_empty_claimed_and_removed_if_nothing_came(tmp_path: Path) -> None:
    claim = prepare_output_folder(tmp_path / "a" / "b", overwrite=False)
    try:
        assert claim.path == tmp_path / "a" / "b" and not list(claim.path.iterdir())  # the probe is gone
        assert FolderLock.take(claim.path) is None  # held: a second claim from here is refused too
    finally:
        claim.release()
    assert not claim.path.exists()  # a run that failed before its first file leaves no trace


def test_a_released_folder_can_be_claimed_again(tmp_path: Path) -> None:
    prepare_output_folder(tmp_path, overwrite=False).release()
    lock = FolderLock.take(tmp_path)
    assert lock is not None
    lock.release()


def test_an_earlier_run_is_removed_only_with_overwrite(tmp_path: Path, capsys, channel) -> None:
    for name in ("summary.json", "live_poses.csv", ".live_summary.json.tmp"):
        (tmp_path / name).write_text("old")
    with pytest.raises(OutputError, match="--overwrite"):
        prepare_output_folder(tmp_path, overwrite=False)
    assert len(list(tmp_path.iterdir())) == 3
    prepare_output_folder(tmp_path, overwrite=True).release()
    assert not list(tmp_path.iterdir())
    assert "removed .live_summary.json.tmp, live_poses.csv, summary.json" in capsys.readouterr().err


def test_a_dead_owner_s_staging_folder_is_removed_a_live_one_kept(tmp_path: Path) -> None:
    dead, alive = tmp_path / f"{STAGING_MARK}dead", tmp_path / f"{STAGING_MARK}keyframes-alive"
    for folder in (dead, alive):
        folder.mkdir()
        (folder / "1.pickle").write_bytes(b"spilled keyframe")
    holder = _holder(alive)
    try:
        assert remove_stale_staging(tmp_path) == [dead.name]
        assert (alive / "1.pickle").read_bytes() == b"spilled keyframe"
    finally:
        holder.communicate("")
    assert remove_stale_staging(tmp_path) == [alive.name]


def test_a_folder_another_process_holds_is_refused_untouched(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text("theirs")
    holder = _holder(tmp_path)
    try:
        with pytest.raises(OutputError, match=rf"another run \(pid {holder.pid}\) is writing there"):
            prepare_output_folder(tmp_path, overwrite=True)
    finally:
        holder.communicate("")
    assert (tmp_path / "summary.json").read_text() == "theirs"


@pytest.mark.parametrize(
    ("name", "ours"),
    [
        ("trajectory.npy", True),
        ("live_summary.json", True),
        ("live_notes.txt", False),
        ("live_videos", False),
        (".summary.json.bak", False),
        ("notes.txt", False),
    ],
)
def test_run_files_are_exact_names(name: str, ours: bool) -> None:
    assert is_run_file(name) is ours


def test_publish_moves_the_files_in_with_the_summary_last(tmp_path: Path, monkeypatch) -> None:
    import os

    target = tmp_path / "out"
    target.mkdir()
    (target / "live_poses.tum").write_text("kept")
    moved: list[str] = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (moved.append(Path(b).name), real_replace(a, b)))
    with staged_folder(target) as staging:
        for name in ("summary.json", "trajectory.npy", "depths.npy"):
            (staging / name).write_text(name)
        publish(staging, target)
    assert moved == ["depths.npy", "trajectory.npy", "summary.json"]
    assert sorted(p.name for p in target.iterdir()) == [
        "depths.npy",
        "live_poses.tum",
        "summary.json",
        "trajectory.npy",
    ]


def test_publish_keeps_its_files_apart_when_another_run_published_meanwhile(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(OutputError, match="from another run while this one ran"), staged_folder(target) as staging:
        (staging / "summary.json").write_text("ours")
        (target / "summary.json").write_text("theirs")
        publish(staging, target)
    assert (target / "summary.json").read_text() == "theirs"
    kept = [entry for entry in target.iterdir() if entry.is_dir()]
    assert len(kept) == 1 and (kept[0] / "summary.json").read_text() == "ours"


def test_a_failure_inside_staging_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), staged_folder(target) as staging:
        (staging / "trajectory.npy").write_bytes(b"partial")
        raise KeyboardInterrupt
    assert not list(target.iterdir())
