"""`vista-edge` run command end to end through its real entry point, with the bundled tiny model."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, write_short_tum

import runtime.sources.recorded as recorded
from runtime.cli import main
from vista_edge.formats.tum import read_tum
from vista_edge.pointcloud import read_ply

FRAMES = 10


@pytest.fixture(scope="module")
def short_tum(tmp_path_factory) -> Path:
    """The first frames of the bundled sample, as a TUM folder."""
    return write_short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def test_run_writes_the_output_folder(short_tum: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["--tum", str(short_tum), "-o", str(out), "--config", "tumrgbd", "-q"]) == 0
    assert "tiny random model" in capsys.readouterr().err
    poses = np.load(out / "trajectory.npy")
    keyframes = len(range(1, FRAMES, 3))
    assert poses.shape == (keyframes, 4, 4) and poses.dtype == np.float32
    assert np.load(out / "scales.npy").shape == (keyframes, 1)
    assert np.load(out / "depths.npy").shape == (keyframes, 224, 224)
    confs = np.load(out / "confs.npz")
    assert confs["confs"].shape == (keyframes, 224, 224) and float(confs["thres"]) == 4.2
    assert np.load(out / "intrinsics.npy").shape == (keyframes, 3, 3)
    graph = np.load(out / "view_graph.npz", allow_pickle=True)
    assert sorted(graph["view_graph"].item()) == list(range(keyframes)) and len(graph["view_names"]) == keyframes
    tum = read_tum(out / "trajectory_tum.txt")
    assert np.allclose(tum.world_T_cam, poses, atol=1e-5)
    with open(out / "pointcloud.ply", "rb") as handle:
        xyz, rgb = read_ply(handle)
    assert len(xyz) == int(np.sum(confs["confs"] > 4.2)) and rgb.dtype == np.uint8
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == FRAMES and summary["keyframes"] == keyframes and not summary["interrupted"]
    assert set(summary["stage_seconds"]) == {"load", "encoder", "decoder", "loop_detection", "graph", "optimisation"}
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ctrl_c_still_writes_what_was_computed(short_tum: Path, tmp_path: Path, monkeypatch) -> None:
    real_open = recorded.open_tum

    class Interrupting:
        """Sends the process a real SIGINT when frame 6 is read: the run stops at the next frame boundary."""

        def __init__(self, source) -> None:
            self.source = source

        def __iter__(self):
            for frame in self.source:
                if frame.seq == 6:
                    os.kill(os.getpid(), signal.SIGINT)
                yield frame

        def __getattr__(self, name):
            return getattr(self.source, name)

    monkeypatch.setattr(recorded, "open_tum", lambda folder: Interrupting(real_open(folder)))
    out = tmp_path / "out"
    assert main(["--tum", str(short_tum), "-o", str(out), "--config", "tumrgbd", "-q"]) == 130
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["frames"] == 6 and summary["keyframes"] == 2
    assert np.load(out / "trajectory.npy").shape == (2, 4, 4)


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        ([], "no input given"),
        (["--tum", "/nonexistent"], "no rgb.txt"),
        (["--images", "/nonexistent/*.png"], "matches no files"),
        (["--tum", "samples/loop2_short", "--config", "nope"], "does not exist"),
        (["--tum", "samples/loop2_short", "--model", "/nonexistent"], "/nonexistent"),
    ],
)
def test_user_errors_are_one_line_and_exit_2(argv: list[str], fragment: str, capsys, monkeypatch) -> None:
    monkeypatch.chdir(REPO)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vista-edge: error: ") and fragment in err[-1]
