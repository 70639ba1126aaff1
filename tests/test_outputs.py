"""Output folder pieces: back-projection, PLY round trip, atomic writes, results without nodes."""

from __future__ import annotations

import io

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.outputs import RunResults, write_output_folder
from vista_edge.pointcloud import backproject, keyframe_points, read_ply, write_ply

K = np.array([[200.0, 0, 112], [0, 210.0, 112], [0, 0, 1]])


@settings(max_examples=20, deadline=None)
@given(depth=st.floats(0.1, 20), u=st.integers(0, 223), v=st.integers(0, 223))
def test_backprojection_projects_back_to_its_pixel(depth: float, u: int, v: int) -> None:
    points = backproject(np.full((224, 224), depth), K)
    projected = K @ points[v, u]
    assert np.allclose(projected[:2] / projected[2], [u, v]) and np.isclose(points[v, u, 2], depth)


def test_keyframe_points_filter_scale_and_move() -> None:
    depth = np.full((224, 224), 2.0)
    conf = np.full((224, 224), 1.0)
    conf[112, 112] = 9.0
    pose = np.eye(4)
    pose[:3, 3] = [1, 2, 3]
    image = np.zeros((224, 224, 3), np.uint8)
    image[112, 112] = [10, 20, 30]
    xyz, rgb = keyframe_points(depth, np.array([1.5]), K, pose, conf, image, 4.2)
    assert np.allclose(xyz, [[1, 2, 6]]) and np.array_equal(rgb, [[10, 20, 30]])


def test_ply_round_trip() -> None:
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(50, 3)).astype(np.float32)
    rgb = rng.integers(0, 255, (50, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    write_ply(buffer, xyz, rgb)
    buffer.seek(0)
    back_xyz, back_rgb = read_ply(buffer)
    assert np.array_equal(back_xyz, xyz) and np.array_equal(back_rgb, rgb)


def _results(n: int) -> RunResults:
    return RunResults(
        timestamps=np.arange(n, dtype=float),
        world_T_cam=np.tile(np.eye(4), (n, 1, 1)),
        scales=np.ones((n, 1)),
        depths=np.ones((n, 224, 224)),
        confs=np.full((n, 224, 224), 5.0),
        intrinsics=np.tile(K, (n, 1, 1)),
        images_rgb=np.zeros((n, 224, 224, 3), np.uint8),
        view_graph={v: [] for v in range(n)},
        view_names=[f"{v}.png" for v in range(n)],
        loop_edges=[(n - 1, 0)] if n > 1 else [],
        point_conf_thres=4.2,
        loop_dist_min=40,
        summary={"frames": n},
    )


def test_output_folder_is_complete_with_no_temporaries(tmp_path) -> None:
    written = write_output_folder(_results(3), tmp_path / "out")
    names = sorted(path.name for path in (tmp_path / "out").iterdir())
    assert names == sorted(path.name for path in written)
    assert "trajectory.png" in names and not any(name.startswith(".") for name in names)
    assert (tmp_path / "out" / "trajectory.npy").stat().st_mode & 0o777 == 0o644


def test_empty_run_still_writes(tmp_path) -> None:
    write_output_folder(_results(0), tmp_path)
    assert np.load(tmp_path / "trajectory.npy").shape == (0, 4, 4)
    assert (tmp_path / "trajectory_tum.txt").read_text() == ""


def test_a_file_system_that_refuses_chmod_still_gets_every_file(tmp_path, monkeypatch) -> None:
    """FAT and exFAT SD cards answer chmod with EPERM: the modes are theirs, the files still ours."""
    import errno
    import os

    def refuse(_path, _mode):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "chmod", refuse)
    written = write_output_folder(_results(3), tmp_path / "card")
    assert {path.name for path in written} == {path.name for path in (tmp_path / "card").iterdir()}
    assert "summary.json" in {path.name for path in written} and "depths.npy" in {path.name for path in written}
