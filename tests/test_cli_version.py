"""`--version` on both CLIs and their subcommands, through the real entry points; no model needed."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
from pathlib import Path

import onnxruntime
import pytest

from export.cli import main as export_main
from runtime.cli import main

SCRIPTS = Path(sys.executable).parent


def _check_runtime_lines(out: str, program: str) -> None:
    lines = out.splitlines()
    assert lines[0] == f"{program} {importlib.metadata.version('vista-edge')}"
    assert f"onnxruntime {onnxruntime.__version__} (build: onnxruntime" in out
    assert f"execution providers: {', '.join(onnxruntime.get_available_providers())}" in lines


@pytest.mark.parametrize(
    "argv",
    [
        ["--version"],
        ["eval", "--version"],
        ["doctor", "--version"],
        ["vocab", "--version"],
        ["vocab", "build", "--version"],
    ],
)
def test_vista_edge_version(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 0
    captured = capsys.readouterr()
    _check_runtime_lines(captured.out, "vista-edge")
    assert captured.err == ""


def test_version_wins_over_missing_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    """`eval --version` needs no trajectories, the run no input or model."""
    with pytest.raises(SystemExit) as stop:
        main(["--tum", "/nonexistent", "--model", "/nonexistent", "--version"])
    assert stop.value.code == 0 and "onnxruntime" in capsys.readouterr().out


def test_vista_export_version_names_torch_and_onnx(capsys: pytest.CaptureFixture[str]) -> None:
    import onnx
    import torch

    with pytest.raises(SystemExit) as stop:
        export_main(["--version"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    _check_runtime_lines(out, "vista-export")
    assert f"torch {torch.__version__}" in out.splitlines() and f"onnx {onnx.__version__}" in out.splitlines()


def test_installed_scripts_print_the_version_anywhere(tmp_path: Path) -> None:
    for script in ("vista-edge", "vista-export"):
        run = subprocess.run(
            [str(SCRIPTS / script), "--version"], cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False
        )
        assert run.returncode == 0, run.stderr
        _check_runtime_lines(run.stdout, script)
