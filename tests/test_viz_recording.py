"""`--viz save:FILE.rrd` through the real entry point, read back with Rerun's own reader and held
against the output folder the same run wrote: keyframes, their final poses and scales, their point
clouds (confidence-filtered, newest `rerun_vis_view_max` in full), loop edges, frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLE, write_short_tum

from runtime.cli import main
from runtime.viz.scene import FULL_STEP, THIN_STEP

rerun_chunk = pytest.importorskip("rerun.chunk")


def read_rrd(path: Path) -> dict[str, list]:
    """Entity path -> its chunks as Arrow record batches, in logging order."""
    store = rerun_chunk.RrdReader(path).stream().collect()
    rows: dict[str, list] = {}
    for chunk in store.stream():
        rows.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return rows


def last(rows: dict[str, list], entity: str, column: str):
    """The newest value of `column` logged at `entity`: by the frame timeline, then by row id (Rerun's
    row ids grow in logging order)."""
    values = [
        (frame, row_id, value)
        for batch in rows[entity]
        if column in batch.schema.names
        for frame, row_id, value in zip(
            batch.column("frame").to_pylist(),
            batch.column("rerun.controls.RowId").to_pylist(),
            batch.column(column).to_pylist(),
            strict=True,
        )
    ]
    return max(values, key=lambda item: item[:2])[2]


def expected_points(depth: np.ndarray, conf: np.ndarray, step: int, thres: float) -> int:
    depth, conf = depth[::step, ::step], conf[::step, ::step]
    return int(np.count_nonzero(np.isfinite(depth) & (depth > 0) & (conf > thres)))


def check_against_outputs(rrd: Path, out: Path, view_max: int = 10) -> dict[str, list]:
    rows = read_rrd(rrd)
    poses = np.load(out / "trajectory.npy")
    scales = np.load(out / "scales.npy").ravel()
    depths = np.load(out / "depths.npy")
    confs = np.load(out / "confs.npz")
    thres = float(confs["thres"])
    count = len(poses)
    clouds = sorted(int(e.split("/")[3]) for e in rows if e.startswith("/world/keyframes/") and e.endswith("/points"))
    assert clouds == list(range(count))
    for k in range(count):
        (translation,) = last(rows, f"/world/keyframes/{k}", "Transform3D:translation")
        (scale,) = last(rows, f"/world/keyframes/{k}", "Transform3D:scale")
        (rotation,) = last(rows, f"/world/keyframes/{k}", "Transform3D:mat3x3")
        assert np.allclose(translation, poses[k, :3, 3], atol=1e-4), k
        assert np.allclose(np.reshape(rotation, (3, 3), order="F"), poses[k, :3, :3], atol=1e-4), k
        assert np.allclose(scale, scales[k], rtol=1e-5), k
        step = FULL_STEP if k >= count - view_max else THIN_STEP
        points = last(rows, f"/world/keyframes/{k}/points", "Points3D:positions")
        assert len(points) == expected_points(depths[k], confs["confs"][k], step, thres), k
    (trajectory,) = last(rows, "/world/trajectory", "LineStrips3D:strips")
    assert np.allclose(trajectory, poses[:, :3, 3], atol=1e-4)
    graph = np.load(out / "view_graph.npz", allow_pickle=True)["view_graph"].item()
    summary = json.loads((out / "summary.json").read_text())
    reach = summary["config"]["neighbor_edge_num"]
    loops = [(i, j) for i, partners in graph.items() for j in partners if i - j > reach]
    strips = last(rows, "/world/loops", "LineStrips3D:strips") if "/world/loops" in rows else []
    assert len(strips) == len(loops)
    ends = np.array([end for strip in strips for end in strip]).reshape(-1, 1, 3)
    assert np.all(np.abs(ends - poses[None, :, :3, 3]).max(axis=2).min(axis=1) < 1e-4)  # between keyframes
    (keyframes,) = last(rows, "/state/keyframes", "Scalars:scalars")
    assert keyframes == summary["keyframes"]
    return rows


def test_save_writes_the_runs_map(tmp_path: Path, capsys) -> None:
    tum = write_short_tum(tmp_path, 12)
    rrd, out = tmp_path / "views" / "run.rrd", tmp_path / "out"
    args = ["--tum", str(tum), "-o", str(out), "--config", "tumrgbd", "-q", "--viz", f"save:{rrd}"]
    assert main(args) == 0
    assert "viz: logged" in capsys.readouterr().err
    rows = check_against_outputs(rrd, out)
    assert "/world/camera/image" in rows and "/timings/encoder_ms" in rows
    # a second run onto the same recording needs --overwrite, which replaces both
    assert main(args) == 2
    assert "exists: pass --overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def test_rerun_save_key_records_into_the_output_folder(tmp_path: Path) -> None:
    tum = write_short_tum(tmp_path, 8)
    config = tmp_path / "official.yaml"
    config.write_text("keyframe_detection: stride\nstride: 3\nrerun_save: true\nrerun_vis_view_max: 1\n")
    out = tmp_path / "out"
    assert main(["--tum", str(tum), "-o", str(out), "--config", str(config), "-q"]) == 0
    check_against_outputs(out / "rerun_recording.rrd", out, view_max=1)


@pytest.mark.slow
def test_sample_run_as_the_readme_gives_it(tmp_path: Path, monkeypatch, capsys) -> None:
    """`vista-edge --tum samples/loop2_short --viz save:out/run.rrd`, in a fresh folder: the loop closes."""
    monkeypatch.chdir(tmp_path)
    assert main(["--tum", str(SAMPLE), "--viz", "save:out/run.rrd"]) == 0
    err = capsys.readouterr().err
    assert "viz: logged" in err and "-> out/run.rrd" in err and "did not finish" not in err, err
    rows = check_against_outputs(tmp_path / "out" / "run.rrd", tmp_path / "out" / "run")  # the default folder
    summary = json.loads((tmp_path / "out" / "run" / "summary.json").read_text())
    assert summary["loops_accepted"] > 0 and "/world/loops" in rows
    frames = {f for batch in rows["/world/camera"] for f in batch.column("frame").to_pylist()}
    assert max(frames) == summary["frames"] - 1  # the camera's last pose is at the last frame
