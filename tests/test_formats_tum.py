"""TUM trajectory files: exact round trips, evo compatibility, and a typed error for every malformed row."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vista_edge.errors import InputError, OutputError
from vista_edge.formats import read_tum, write_tum
from vista_edge.trajectory import Trajectory

DATA = Path(__file__).parent / "data"


def _random_trajectory(seed: int, n: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.normal(scale=3.0, size=(n, 3))
    timestamps = 1.7e9 + np.cumsum(rng.uniform(1e-3, 0.1, size=n))
    return Trajectory(timestamps, poses)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40))
def test_write_read_round_trip_is_exact_for_positions_and_timestamps(seed: int, n: int) -> None:
    trajectory = _random_trajectory(seed, n)
    buffer = io.StringIO()
    write_tum(trajectory, buffer)
    back = read_tum(io.StringIO(buffer.getvalue()))
    np.testing.assert_array_equal(back.timestamps, trajectory.timestamps)
    np.testing.assert_array_equal(back.positions_xyz, trajectory.positions_xyz)
    np.testing.assert_allclose(back.world_T_cam[:, :3, :3], trajectory.world_T_cam[:, :3, :3], atol=1e-12)


def test_reads_evo_test_data_like_evo(tmp_path: Path) -> None:
    from evo.tools import file_interface

    path = DATA / "freiburg1_xyz-groundtruth.txt"
    ours = read_tum(path)
    theirs = file_interface.read_tum_trajectory_file(str(path))
    assert len(ours) == theirs.num_poses == 3000
    np.testing.assert_array_equal(ours.timestamps, theirs.timestamps)
    np.testing.assert_allclose(ours.world_T_cam, np.asarray(theirs.poses_se3), atol=1e-12)
    written = tmp_path / "copy.txt"
    write_tum(ours, written)
    again = file_interface.read_tum_trajectory_file(str(written))
    np.testing.assert_allclose(np.asarray(again.poses_se3), ours.world_T_cam, atol=1e-12)


def test_quaternion_order_is_scalar_last_and_normalised() -> None:
    text = "0.0 1 2 3 0 0 2 2\n"  # 90 degrees about z, unnormalised
    pose = read_tum(io.StringIO(text)).world_T_cam[0]
    np.testing.assert_allclose(pose[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_array_equal(pose[:3, 3], [1, 2, 3])


def test_comments_and_blank_lines_are_skipped() -> None:
    text = "# header\n\n1.0 0 0 0 0 0 0 1\n  # indented comment\n2.0 1 0 0 0 0 0 1\n"
    trajectory = read_tum(io.StringIO(text))
    np.testing.assert_array_equal(trajectory.timestamps, [1.0, 2.0])


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("1.0 0 0 0 0 0 0 1 5\n", "line 1: expected 8"),
        ("1.0 0 0 0 0 0 1\n", "got 7 fields"),
        ("1.0,0,0,0,0,0,0,1\n", "got 1 fields"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 x 0 0 0 0 1\n", "line 2: non-numeric"),
        ("1.0 0 0 nan 0 0 0 1\n", "NaN or infinite"),
        ("1.0 0 0 0 0 0 0 0\n", "zero quaternion"),
        ("2.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n", "line 2: timestamp does not increase"),
        ("# only a comment\n", "holds no poses"),
    ],
)
def test_malformed_rows_raise_input_error_naming_the_format(text: str, fragment: str) -> None:
    with pytest.raises(InputError, match=fragment) as info:
        read_tum(io.StringIO(text))
    assert "\n" not in str(info.value)


def test_missing_file_and_unwritable_target_are_typed(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        read_tum(tmp_path / "absent.txt")
    with pytest.raises(OutputError, match="writable"):
        write_tum(_random_trajectory(0, 3), tmp_path / "no_such_dir" / "out.txt")


def test_trajectory_rejects_inconsistent_shapes() -> None:
    with pytest.raises(ValueError, match="world_T_cam"):
        Trajectory(np.arange(3.0), np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(ValueError, match="increasing"):
        Trajectory(np.array([1.0, 1.0]), np.tile(np.eye(4), (2, 1, 1)))
