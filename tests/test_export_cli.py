"""`vista-export` end to end through its real console script: help, progress, precisions, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from export.tiny import tiny_state_dict
from runtime.onnx.frontend import OnnxFrontend

SCRIPT = Path(sys.executable).with_name("vista-export")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=300)


def _assert_one_line_error(result: subprocess.CompletedProcess, fragment: str) -> None:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("vista-export: error: ") and fragment in lines[0], lines[0]
    assert "Traceback" not in result.stderr


def test_help_explains_the_command() -> None:
    result = _run("--help")
    assert result.returncode == 0
    for word in ("CHECKPOINT", "--precision", "fp16", "int8", "--verify", "--no-verify", "--tiny", "--force", "-o"):
        assert word in result.stdout, word


@pytest.mark.slow  # a full export in a subprocess; CI runs it
def test_tiny_int8_export_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "int8"
    result = _run("--tiny", "--seed", "3", "-o", str(out), "--precision", "int8")
    assert result.returncode == 0, result.stderr
    stages = [line for line in result.stdout.splitlines() if line.rstrip().endswith(" s")]
    assert len(stages) >= 6  # weights, three graphs, verify, write, each with its time
    assert "int8: tokens" in result.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["precision"] == "int8" and manifest["verification"]["tokens_cosine"] >= 0.999
    frontend = OnnxFrontend(out)
    view = frontend.encode(torch.zeros(224, 224, 3, dtype=torch.uint8).numpy())
    assert frontend.associate(view, view).has_points


def test_no_verify_skips_verification(tmp_path: Path) -> None:
    result = _run("--tiny", "-o", str(tmp_path / "m"), "--no-verify")
    assert result.returncode == 0, result.stderr
    assert "verify against" not in result.stdout and "not verified" in result.stdout
    assert json.loads((tmp_path / "m" / "manifest.json").read_text())["verification"] == {}


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("checkpoints")
    state = tiny_state_dict()
    good = folder / "good.pth"
    torch.save({"model": state}, good)
    files = {
        "missing_keys": {"model": {k: v for k, v in state.items() if not k.startswith("dec_norm")}},
        "unexpected": {"model": {**state, "bogus.weight": torch.zeros(2)}},
        "shape": {"model": {**state, "decoder_embed.bias": torch.zeros(65)}},
        "int": {"model": {**state, "dec_norm.weight": torch.ones(64, dtype=torch.int32)}},
    }
    paths = {"good": good}
    for name, content in files.items():
        paths[name] = folder / f"{name}.pth"
        torch.save(content, paths[name])
    paths["text"] = folder / "notes.pth"
    paths["text"].write_text("not a checkpoint")
    paths["truncated"] = folder / "truncated.pth"
    paths["truncated"].write_bytes(good.read_bytes()[:10_000])
    return paths


@pytest.mark.parametrize(
    ("case", "fragment"),
    [
        # one torch start-up each: the quick run keeps one, test_export_checkpoint covers the rest in-process
        ("missing_file", "does not exist"),
        pytest.param("text", "not a", marks=pytest.mark.slow),
        pytest.param("truncated", "truncated", marks=pytest.mark.slow),
        pytest.param("missing_keys", "2 STA keys missing (dec_norm.weight, dec_norm.bias)", marks=pytest.mark.slow),
        pytest.param("unexpected", "1 unexpected keys (bogus.weight)", marks=pytest.mark.slow),
        pytest.param("shape", "wrong shape", marks=pytest.mark.slow),
        pytest.param("int", "dtype torch.int32", marks=pytest.mark.slow),
    ],
)
def test_bad_checkpoint_is_one_line_and_exit_2(
    checkpoints: dict[str, Path], tmp_path: Path, case: str, fragment: str
) -> None:
    path = checkpoints.get(case, tmp_path / "absent.pth")
    result = _run(str(path), "-o", str(tmp_path / "out"))
    _assert_one_line_error(result, fragment)
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_bad_override_and_usage(checkpoints: dict[str, Path], tmp_path: Path) -> None:
    _assert_one_line_error(
        _run(str(checkpoints["good"]), "--override", "dec_depth", "-o", str(tmp_path)), "KEY=INTEGER"
    )
    usage = _run()
    assert usage.returncode == 2 and "CHECKPOINT or --tiny" in usage.stderr


@pytest.mark.slow  # a full export in a subprocess; CI runs it
def test_real_checkpoint_exports(checkpoints: dict[str, Path], tmp_path: Path) -> None:
    result = _run(str(checkpoints["good"]), "-o", str(tmp_path / "fp32"))
    assert result.returncode == 0, result.stderr
    assert "load checkpoint" in result.stdout and "fp32: tokens" in result.stdout
    assert OnnxFrontend(tmp_path / "fp32").manifest.checkpoint_sha256 != ""
