"""Bad values in recorded inputs and configs: one line naming file and line, exit 2, before the model loads."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fault_harness import assert_one_line_error, check_run_folder, run_to_end, short_tum

FRAMES = 24


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def _with_listing(tum: Path, folder: Path, edit) -> Path:
    """A copy of `tum` (images linked) whose rgb.txt lines went through `edit`."""
    folder.mkdir()
    (folder / "rgb").symlink_to(tum / "rgb")
    lines = (tum / "rgb.txt").read_bytes().splitlines()
    (folder / "rgb.txt").write_bytes(b"\n".join(edit(lines)) + b"\n")
    return folder


def _run(*args: str):
    return run_to_end("vista-edge", *args)


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda lines: [b"inf" + lines[0][lines[0].index(b" ") :], *lines[1:]], "rgb.txt:1: timestamp 'inf'"),
        (lambda lines: [*lines[:2], b"nan" + lines[2][lines[2].index(b" ") :], *lines[3:]], "rgb.txt:3: timestamp"),
        (lambda lines: [lines[0], b"# caf\xe9", *lines[1:]], "rgb.txt:2: not UTF-8"),
        (lambda lines: [lines[0], *lines[:-1]], "rgb.txt:2: timestamp repeats"),
        (lambda lines: [lines[1], lines[0], *lines[2:]], "rgb.txt:2: timestamp goes back"),
    ],
    ids=["inf", "nan", "not-utf8", "duplicate", "backwards"],
)
def test_bad_listing_is_one_line_naming_the_line(tum: Path, tmp_path: Path, edit, fragment: str) -> None:
    folder = _with_listing(tum, tmp_path / "bad", edit)
    run = _run("--tum", str(folder), "-o", str(tmp_path / "out"))
    assert_one_line_error(run, fragment)
    assert "phase: model" not in run.stderr and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (b"stride: 3\npoint_conf_thres: .nan\n", "bad.yaml:2: config key 'point_conf_thres' is nan"),
        (b"stride: 3\nflow_thres: .inf\n", "bad.yaml:2: config key 'flow_thres' is inf"),
        (b"stride: .inf\n", "bad.yaml:1: config key 'stride'"),
        (b"# r\xe9glages\nstride: 3\n", "bad.yaml:1: not UTF-8"),
    ],
    ids=["nan", "inf", "inf-int", "not-utf8"],
)
def test_bad_config_is_one_line_naming_the_line(tum: Path, tmp_path: Path, text: bytes, fragment: str) -> None:
    (tmp_path / "bad.yaml").write_bytes(text)
    run = _run("--tum", str(tum), "-o", str(tmp_path / "out"), "--config", str(tmp_path / "bad.yaml"))
    assert_one_line_error(run, fragment)


def test_a_model_file_instead_of_its_folder_names_the_folder(tum: Path, tmp_path: Path) -> None:
    from conftest import TINY_MODEL

    run = _run("--tum", str(tum), "-o", str(tmp_path / "out"), "--model", str(TINY_MODEL / "manifest.json"))
    assert_one_line_error(
        run, f"is a file: --model takes the export folder that holds manifest.json (here perhaps {TINY_MODEL})"
    )


def test_flow_keyframing_reads_every_frame_past_max_view_num(tum: Path, tmp_path: Path) -> None:
    """The sample moves > 5 px between most frames: plain flow passes max_view_num and keeps reading."""
    config = tmp_path / "flow.yaml"
    config.write_text("keyframe_detection: flow\nmax_view_num: 10\n")
    run = _run("--tum", str(tum), "-o", str(tmp_path / "out"), "--config", str(config))
    assert run.process.returncode == 0, run.stderr
    summary = check_run_folder(tmp_path / "out")
    assert summary["frames"] == FRAMES and summary["keyframes"] == 11
    assert summary["max_view_num_reached_at_frame"] < FRAMES - 1
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["config"]["keyframe_detection"] == "flow"


@pytest.mark.slow
def test_flow_keyframing_takes_the_official_keyframes_of_every_frame(tum: Path, tmp_path: Path) -> None:
    run = _run("--tum", str(tum), "-o", str(tmp_path / "out"), "--config", "live")
    assert run.process.returncode == 0, run.stderr
    summary = check_run_folder(tmp_path / "out")
    # frames 1, 3 and 5 move less than flow_thres (5 px) from their keyframe: 21 keyframes of 24 frames
    assert summary["frames"] == FRAMES and summary["keyframes"] == 21
