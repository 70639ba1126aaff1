"""`--providers` / `--provider-option` on recorded runs and `vista-edge doctor`, through the real entry points (CPU)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import onnxruntime as ort
import pytest
from conftest import SAMPLE, write_short_tum

from runtime.cli import main

FRAMES = 4
NO_TRT = "TensorrtExecutionProvider" not in ort.get_available_providers()


@pytest.fixture(scope="module")
def short_tum(tmp_path_factory) -> Path:
    return write_short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


@pytest.mark.skipif(not NO_TRT, reason="needs a build without TensorRT")
def test_run_says_which_provider_runs_and_why_one_was_skipped(short_tum: Path, tmp_path: Path, caplog) -> None:
    argv = ["--tum", str(short_tum), "-o", str(tmp_path / "out"), "--config", "tumrgbd"]
    argv += ["--providers", "tensorrt,cpu", "--provider-option", "cpu.threads=1"]
    assert main(argv) == 0  # (pytest's log capture stands in for the `vista-edge: ` stderr handler)
    assert "tensorrt skipped: not in this onnxruntime build (onnxruntime)" in caplog.text
    assert "providers: encoder, decoder, point_head run on cpu" in caplog.text
    assert (tmp_path / "out" / "trajectory_tum.txt").is_file()


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--providers", "gpu"], "unknown execution provider 'gpu' (did you mean cuda or tensorrt?)"),
        (["--providers", "cpu", "--provider-option", "tensorrt.fp16=false"], "tensorrt is not in --providers cpu"),
        (["--provider-option", "cuda.conv_algo=fastest"], "choose one of EXHAUSTIVE, HEURISTIC, DEFAULT"),
    ],
)
def test_bad_provider_choices_are_one_line_and_exit_2(argv, fragment, tmp_path: Path, capsys) -> None:
    assert main(["--tum", str(SAMPLE), "-o", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vista-edge: error: ") and fragment in err[0]
    assert not (tmp_path / "out").exists()  # refused before the output folder or the input is touched


def test_doctor_on_cpu(capsys) -> None:
    assert main(["doctor", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    assert f"onnxruntime {ort.__version__} imported; installed builds: onnxruntime" in out
    assert "providers in this build: " in out and "accelerators seen: " in out
    assert "would use, in order: " in out and "ok: every provider asked for runs" in out
    for graph in ("encoder", "decoder", "point_head"):
        assert f"cpu       {graph:<12}cpu" in out


@pytest.mark.skipif(not NO_TRT, reason="needs a build without TensorRT")
def test_doctor_names_a_missing_provider(capsys) -> None:
    assert (
        main(["doctor", "--providers", "tensorrt,cpu", "--provider-option", "tensorrt.fp16=false", "--repeat", "1"])
        == 1
    )
    out = capsys.readouterr().out
    assert "problem: tensorrt skipped: not in this onnxruntime build" in out and "'.[tensorrt]'" in out


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--model", "/nonexistent"], "/nonexistent does not exist"),
        (["--providers", "tpu"], "unknown execution provider 'tpu'"),
        (["--repeat", "0"], "--repeat 0"),
    ],
)
def test_doctor_bad_input_is_one_line(argv, fragment, capsys) -> None:
    assert main(["doctor", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vista-edge: error: ") and fragment in err[-1]


def test_doctor_console_script(tmp_path: Path) -> None:
    script = Path(sys.executable).with_name("vista-edge")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run(
        [str(script), "doctor", "--repeat", "1"], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "point_head" in done.stdout and "Traceback" not in done.stderr


def test_live_keyframe_job_carries_the_choice(tmp_path: Path) -> None:
    import pickle

    from runtime.keyframes.job import SlamJob
    from runtime.onnx.providers import parse_choice

    choice = parse_choice("openvino:GPU,cpu", ["cpu.threads=2"])
    job = SlamJob(output=tmp_path, providers=choice)
    assert pickle.loads(pickle.dumps(job)).providers == choice  # crosses the spawn to the keyframe process
    assert SlamJob(output=tmp_path).providers is None


def test_two_builds_installed_together_stop_the_run_in_one_line(tmp_path: Path) -> None:
    fake = tmp_path / "site" / "onnxruntime_gpu-1.31.1.dist-info"
    fake.mkdir(parents=True)
    (fake / "METADATA").write_text("Metadata-Version: 2.1\nName: onnxruntime-gpu\nVersion: 1.31.1\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site"), "XDG_CACHE_HOME": str(tmp_path)}
    script = Path(sys.executable).with_name("vista-edge")
    argv = [str(script), "--tum", str(SAMPLE), "-o", str(tmp_path / "out")]
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vista-edge: error: 2 onnxruntime builds are installed together")
    assert "onnxruntime-gpu 1.31.1" in lines[0] and "pip uninstall -y onnxruntime onnxruntime-gpu" in lines[0]
    assert not (tmp_path / "out").exists()
    doctor = subprocess.run([str(script), "doctor"], capture_output=True, text=True, env=env, timeout=120)
    assert doctor.returncode == 1 and "problem: more than one onnxruntime build is installed" in doctor.stdout
