"""`vista-export` faults through its real console script: unwritable folders, re-export, stops (issue 10)."""

from __future__ import annotations

import json
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest
from fault_harness import Run, assert_no_temporaries, assert_one_line_error, read_only_folder, run_to_end

EXPORT_FILES = ["decoder.onnx", "encoder.onnx", "manifest.json", "point_head.onnx"]


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    folder, clean_up = read_only_folder(tmp_path / "ro")
    yield folder
    clean_up()


def _export(out: Path, *extra: str) -> Run:
    return run_to_end("vista-export", "--tiny", "--no-verify", "-o", str(out), *extra)


def test_an_existing_unwritable_folder_is_one_line(read_only: Path) -> None:
    assert_one_line_error(_export(read_only), "cannot write", program="vista-export")


@pytest.mark.slow  # three exports
def test_a_re_export_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "model"
    assert _export(out, "--seed", "1").process.returncode == 0
    first = json.loads((out / "manifest.json").read_text())["checkpoint_sha256"]
    refused = _export(out, "--seed", "2")
    assert_one_line_error(refused, "--overwrite", program="vista-export")
    assert "generate tiny weights" not in refused.stdout  # refused before any work
    assert json.loads((out / "manifest.json").read_text())["checkpoint_sha256"] == first
    assert _export(out, "--seed", "2", "--overwrite").process.returncode == 0
    assert json.loads((out / "manifest.json").read_text())["checkpoint_sha256"] != first
    assert sorted(entry.name for entry in out.iterdir()) == EXPORT_FILES
    assert_no_temporaries(out)


@pytest.mark.parametrize("number", [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)])
def test_a_stop_during_export_leaves_no_staging_folder(tmp_path: Path, number: signal.Signals) -> None:
    out = tmp_path / "model"
    phase = "export decoder (fp32)"
    run = Run("vista-export", "--tiny", "--no-verify", "-o", str(out), hold=phase)
    run.wait_for_phase(phase)
    run.send(number)
    assert run.finish() == 128 + number, run.stderr
    assert "Traceback" not in run.stderr and f"stopped by {number.name}" in run.stderr
    assert not out.exists()
    assert_no_temporaries(out)


@pytest.mark.slow
def test_an_override_the_checkpoint_does_not_match_blames_the_override(tmp_path: Path) -> None:
    import torch

    from export.tiny import tiny_state_dict

    checkpoint = tmp_path / "tiny.pth"
    torch.save({"model": tiny_state_dict()}, checkpoint)  # the tiny decoder has 4 blocks
    run = run_to_end("vista-export", str(checkpoint), "-o", str(tmp_path / "m"), "--override", "dec_depth=3")
    assert_one_line_error(run, "does not match --override dec_depth=3", program="vista-export")
