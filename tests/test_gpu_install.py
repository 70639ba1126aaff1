"""The GPU path as users install it, on this GPU-less machine: `pip install -e '.[gpu]'`, then doctor and a run.

Slow: the first run builds a venv with the `gpu` extra (onnxruntime-gpu and NVIDIA's CUDA / cuDNN
wheels, ~2.7 GB) under `$XDG_CACHE_HOME/vista-edge/test-venvs/`, keyed by the extras' text, and
later runs reuse it (re-pointing its editable install at this checkout). With the CUDA libraries
preloaded from pip, what is missing here must be the driver, never a CUDA library. The `tensorrt`
extra itself cannot be installed here: NVIDIA's `tensorrt-cu13-libs` on PyPI is a stub that
downloads the real wheel from NVIDIA's own index at install time, which this machine cannot reach.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import write_short_tum

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
EXTRAS = PYPROJECT["project"]["optional-dependencies"]
RAW_LOG = ("[E:onnxruntime", "[W:onnxruntime", "EP Error", "Falling back", "\x1b[")
CUDA_LIBRARIES = ("libcublas", "libcudart", "libcudnn", "libcurand", "libcufft", "libnvrtc")


def _pip(python: Path, *args: str, timeout: int = 1800) -> None:
    done = subprocess.run([str(python), "-m", "pip", "-q", *args], capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]


@pytest.fixture(scope="module")
def gpu_venv() -> Path:
    """A venv made by the README's GPU install, cached across runs; its vista-edge is this checkout."""
    key = hashlib.sha256(json.dumps([PYPROJECT["project"]["dependencies"], EXTRAS["gpu"]]).encode()).hexdigest()[:12]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vista-edge" / "test-venvs"
    base.mkdir(parents=True, exist_ok=True)
    venv = base / f"gpu-{key}"
    python = venv / "bin" / "python"
    with open(base / f"gpu-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one build at a time; a second test run waits and reuses it
        if (venv / "complete").is_file():
            _pip(python, "install", "--no-deps", "-e", str(REPO))
        else:
            shutil.rmtree(venv, ignore_errors=True)  # a build that was cut short
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
            _pip(python, "install", "-e", f"{REPO}[gpu]")
            (venv / "complete").write_text("pip install -e '.[gpu]'\n")
    return venv


def _doctor(venv: Path, providers: str, tmp_path: Path) -> subprocess.CompletedProcess:
    argv = [str(venv / "bin" / "vista-edge"), "doctor", "--model", "models/tiny", "--providers", providers]
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    return subprocess.run([*argv, "--repeat", "1"], capture_output=True, text=True, cwd=REPO, env=env, timeout=600)


def _problems(done: subprocess.CompletedProcess) -> list[str]:
    return [line for line in done.stdout.splitlines() if line.startswith("problem: ")]


def test_the_gpu_extra_gives_a_complete_cuda_stack_and_doctor_names_the_missing_driver(gpu_venv, tmp_path) -> None:
    done = _doctor(gpu_venv, "cuda,cpu", tmp_path)
    assert done.returncode == 1, done.stdout + done.stderr
    assert _problems(done) == [
        "problem: cuda: no NVIDIA driver (libcuda.so.1 not found): install NVIDIA driver >= 580 on a machine with an "
        "NVIDIA GPU, or run on the CPU: --providers cpu"
    ]
    everything = done.stdout + done.stderr
    assert not [marker for marker in RAW_LOG if marker in everything], everything
    assert not [name for name in CUDA_LIBRARIES if name in everything]  # preloaded from NVIDIA's pip wheels


def test_with_the_gpu_extra_tensorrt_lacks_only_its_own_libraries(gpu_venv, tmp_path) -> None:
    done = _doctor(gpu_venv, "tensorrt,cpu", tmp_path)
    assert done.returncode == 1
    assert _problems(done) == [
        "problem: tensorrt: TensorRT 10 missing (libnvinfer.so.10): pip install -e '.[tensorrt]'"
    ]
    assert not [name for name in CUDA_LIBRARIES if name in done.stdout + done.stderr]


def test_the_tensorrt_extra_brings_the_tensorrt_major_the_provider_links(gpu_venv) -> None:
    provider = next(gpu_venv.glob("lib/python3*/site-packages/onnxruntime/capi/libonnxruntime_providers_tensorrt.so"))
    linked = provider.read_bytes()
    assert b"libnvinfer.so.10\x00" in linked and b"libnvinfer.so.11\x00" not in linked
    assert "tensorrt-cu13-libs>=10.13,<11" in EXTRAS["tensorrt"] and "vista-edge[gpu]" in EXTRAS["tensorrt"]
    assert "tensorrt-cu12-libs>=10.9,<11" in EXTRAS["tensorrt-cu12"]


def test_a_run_whose_gpu_provider_falls_back_says_why_in_one_line(gpu_venv, tmp_path) -> None:
    tum = tmp_path / "tum"
    tum.mkdir()
    write_short_tum(tum, 4)
    argv = [str(gpu_venv / "bin" / "vista-edge"), "--tum", str(tum), "-o", str(tmp_path / "out"), "--config", "tumrgbd"]
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run([*argv, "--providers", "cuda,cpu"], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    causes = [line for line in done.stderr.splitlines() if "cuda skipped" in line]
    assert causes == [
        "vista-edge: warning: cuda skipped for encoder, decoder, point_head: "
        "no NVIDIA driver (libcuda.so.1 not found): install NVIDIA driver >= 580 on a machine with an NVIDIA GPU, "
        "or run on the CPU: --providers cpu"
    ]
    assert not [marker for marker in RAW_LOG if marker in done.stdout + done.stderr]
    assert (tmp_path / "out" / "trajectory_tum.txt").is_file()


def _resolve(extra: str, tmp_path: Path) -> dict[str, str]:
    """What `pip install '.[extra]'` would install into an empty environment: name -> version."""
    report = tmp_path / f"{extra}.json"
    _pip(
        Path(sys.executable), "install", "--dry-run", "--ignore-installed", "--report", str(report), f"{REPO}[{extra}]"
    )
    return {
        item["metadata"]["name"].lower(): item["metadata"]["version"]
        for item in json.loads(report.read_text())["install"]
    }


def test_the_cpu_extra_installs_no_nvidia_wheel(tmp_path) -> None:
    names = _resolve("cpu", tmp_path)
    assert "onnxruntime" in names
    assert not [name for name in names if name.startswith(("nvidia", "onnxruntime-gpu", "tensorrt"))]


def test_the_gpu_extras_install_what_the_readme_table_says(tmp_path) -> None:
    gpu = _resolve("gpu", tmp_path)
    assert int(gpu["onnxruntime-gpu"].split(".")[1]) >= 27 and "onnxruntime" not in gpu
    assert {"nvidia-cublas", "nvidia-cuda-runtime", "nvidia-cudnn-cu13"} <= set(gpu)
    cu12 = _resolve("gpu-cu12", tmp_path)
    assert cu12["onnxruntime-gpu"] == "1.26.0"
    assert {"nvidia-cublas-cu12", "nvidia-cuda-runtime-cu12", "nvidia-cudnn-cu12"} <= set(cu12)
    assert not [name for name in cu12 if name.startswith("nvidia") and "cu13" in name]
