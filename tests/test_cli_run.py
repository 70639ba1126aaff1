"""`vista-edge` run command end to end through its real entry point, with the bundled tiny model."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, SAMPLE, write_short_tum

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


USER_ERRORS = [
    ([], "no input given"),
    (["--tum", "/nonexistent"], "no rgb.txt"),
    (["--images", "/nonexistent/*.png"], "matches no files"),
    (["--video", "/nonexistent.mp4"], "no such file"),
    (["--euroc", "/nonexistent"], "no mav0/cam0/data.csv"),
    (["--tum", str(SAMPLE), "--config", "nope"], "does not exist"),
    (["--tum", str(SAMPLE), "--model", "/nonexistent"], "/nonexistent"),
    (["--camera", "oak", "--udp-json", "127.0.0.1:9", "--gps-origin=-95,149.16,584"], "off the globe"),
]


@pytest.mark.parametrize(("argv", "fragment"), USER_ERRORS)
def test_user_errors_are_one_line_and_exit_2(argv: list[str], fragment: str, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vista-edge: error: ") and fragment in err[-1]
    assert not Path("out").exists()  # nothing is left behind: no default folder for a run that never started


def test_a_run_without_o_writes_a_fresh_numbered_folder(short_tum: Path, capsys) -> None:
    """As Ultralytics' runs/detect/predict, predict2: an earlier run (or the README's sample) never blocks the next."""
    Path("out/sample").mkdir(parents=True)
    (Path("out/sample") / "notes.txt").write_text("not a run")
    for expected in ("out/run", "out/run2"):
        assert main(["--tum", str(short_tum), "--config", "tumrgbd"]) == 0
        assert json.loads((Path(expected) / "summary.json").read_text())["frames"] == FRAMES
        assert capsys.readouterr().err.strip().splitlines()[-1].endswith(f"-> {expected}/")
    assert sorted(p.name for p in Path("out").iterdir()) == ["run", "run2", "sample"]


@pytest.mark.parametrize(
    "argv",
    [[], ["--tum", "/nonexistent"], ["--camera", "oak", "--udp-json", "127.0.0.1:9", "--gps-origin=-95,0,0"]],
)
def test_input_errors_come_before_output_folder_errors(argv: list[str], tmp_path: Path, capsys) -> None:
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("not a run")
    assert main([*argv, "-o", str(taken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "taken" not in err and err.startswith("vista-edge: error: ")


def test_output_folder_errors_name_the_folder_as_it_was_chosen(short_tum: Path, tmp_path: Path, capsys) -> None:
    Path("out").write_text("a file where the default folder goes")
    assert main(["--tum", str(short_tum)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vista-edge: error: the default output folder out/run: ") and "is a file" in err[-1]
    earlier = tmp_path / "earlier"
    earlier.mkdir()
    (earlier / "summary.json").write_text("{}")
    assert main(["--tum", str(short_tum), "-o", f"{earlier}/"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(f"vista-edge: error: -o {earlier}/ holds an")
    config = tmp_path / "run.yaml"
    config.write_text(f"output_dir: {earlier}\n")
    assert main(["--tum", str(short_tum), "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"vista-edge: error: the config's output_dir {earlier} holds an earlier run")


def test_a_default_folder_the_run_never_wrote_to_is_removed(short_tum: Path, capsys) -> None:
    assert main(["--tum", str(short_tum), "--model", "/nonexistent"]) == 2
    assert "/nonexistent" in capsys.readouterr().err
    assert not Path("out/run").exists()


def readme_sample_command() -> list[str]:
    """The `vista-edge …` part of the README's first command (Set up), as a user types it."""
    setup = (REPO / "README.md").read_text().split("## Set up", 1)[1]
    first = setup.split("```", 2)[1]
    command = first.split("&&")[-1].split()
    assert command[0] == ".venv/bin/vista-edge", first
    return [str(Path(sys.executable).with_name("vista-edge")), *command[1:]]


@pytest.mark.slow
def test_the_readme_sample_first_then_the_runs_that_use_the_default_folder(short_tum: Path) -> None:
    """The README's sample command, then runs without -o: out/sample is written, every default-folder case holds."""
    os.symlink(REPO / "samples", "samples")  # the README's command is relative to the repository root
    sample = subprocess.run(readme_sample_command(), capture_output=True, text=True, timeout=900, check=False)
    assert sample.returncode == 0, sample.stderr
    assert json.loads(Path("out/sample/summary.json").read_text())["frames"] == 150
    assert "ORBvoc" not in sample.stderr  # the built-in preset's missing vocabulary is not worth a warning
    script = readme_sample_command()[0]
    for argv, fragment in USER_ERRORS:
        run = subprocess.run([script, *argv], capture_output=True, text=True, timeout=300, check=False)
        assert run.returncode == 2 and run.stderr.strip().splitlines()[-1].startswith("vista-edge: error: ")
        assert fragment in run.stderr.strip().splitlines()[-1], run.stderr
    run = subprocess.run([script, "--tum", str(short_tum)], capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stderr.strip().splitlines()[-1].endswith("-> out/run/")
    assert json.loads(Path("out/run/summary.json").read_text())["frames"] == FRAMES
