"""`vista_edge.output_folder` and `vista_edge.staging`: the checks before a run, atomic publishing."""

from __future__ import annotations

from pathlib import Path

import pytest

from vista_edge.errors import OutputError
from vista_edge.output_folder import is_run_file, prepare_output_folder
from vista_edge.staging import publish, staged_folder, staging_prefix


def test_a_new_folder_is_accepted_and_not_created(tmp_path: Path) -> None:
    assert prepare_output_folder(tmp_path / "a" / "b", overwrite=False) == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()


def test_an_earlier_run_is_removed_only_with_overwrite(tmp_path: Path) -> None:
    for name in ("summary.json", "live_poses.csv", ".depths.npy.x1y2"):
        (tmp_path / name).write_text("old")
    with pytest.raises(OutputError, match="--overwrite"):
        prepare_output_folder(tmp_path, overwrite=False)
    assert len(list(tmp_path.iterdir())) == 3
    prepare_output_folder(tmp_path, overwrite=True)
    assert not list(tmp_path.iterdir())


def test_a_killed_run_s_staging_folder_is_removed(tmp_path: Path) -> None:
    target = tmp_path / "out"
    leftover = tmp_path / (staging_prefix(target) + "abc")
    leftover.mkdir()
    (leftover / "depths.npy").write_bytes(b"half")
    prepare_output_folder(target, overwrite=False)
    assert not leftover.exists()


@pytest.mark.parametrize(
    ("name", "ours"),
    [("trajectory.npy", True), ("live_summary.json", True), (".pointcloud.ply.k3j", True), ("notes.txt", False)],
)
def test_run_files_are_recognised(name: str, ours: bool) -> None:
    assert is_run_file(name) is ours


def test_publish_renames_onto_a_missing_or_empty_target_and_merges_otherwise(tmp_path: Path) -> None:
    for target, existing in ((tmp_path / "new", None), (tmp_path / "empty", []), (tmp_path / "live", ["live_x"])):
        if existing is not None:
            target.mkdir()
            for name in existing:
                (target / name).write_text("kept")
        with staged_folder(target) as staging:
            (staging / "summary.json").write_text("{}")
            publish(staging, target)
        assert (target / "summary.json").read_text() == "{}"
        assert all((target / name).read_text() == "kept" for name in existing or [])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "live", "new"]  # no staging left


def test_a_failure_inside_staging_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), staged_folder(target) as staging:
        (staging / "trajectory.npy").write_bytes(b"partial")
        raise KeyboardInterrupt
    assert not list(tmp_path.iterdir())
