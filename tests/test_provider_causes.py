"""onnxruntime's real failure texts -> one cause line with the fix (runtime.onnx.provider_causes, start_failures).

The texts in tests/data/onnxruntime_errors/ were printed by onnxruntime-gpu 1.32.0 (`.[gpu]`) and
1.26.0 (`.[gpu-cu12]`) on this machine (no GPU, no driver), before and after
`onnxruntime.preload_dlls()`; the two `issue_*` files are the texts users of a GPU machine
quoted in public issues (a CUDA 13 build on an older driver, a driver without a visible GPU).
"""

from __future__ import annotations

import io
from contextlib import redirect_stdout
from pathlib import Path

import pytest

from runtime.onnx import start_failures
from runtime.onnx.provider_causes import Machine, diagnose, gpu_extra, missing_library

ERRORS = Path(__file__).parent / "data" / "onnxruntime_errors"
NO_DRIVER_13 = Machine(build_cuda=13)
NO_DRIVER_12 = Machine(build_cuda=12)
DRIVER_12_4 = Machine(build_cuda=13, driver_cuda=(12, 4), has_driver=True)
DRIVER_13_0 = Machine(build_cuda=13, driver_cuda=(13, 0), has_driver=True)


def text(name: str) -> str:
    return (ERRORS / f"{name}.txt").read_text()


@pytest.mark.parametrize(
    ("name", "alias", "machine", "problem", "fix"),
    [
        ("ort132_cuda", "cuda", NO_DRIVER_13, "CUDA 13 runtime missing (libcublasLt.so.13)", "pip install -e '.[gpu]'"),
        ("ort132_cuda_preloaded", "cuda", NO_DRIVER_13, "no NVIDIA driver (libcuda.so.1 not found)", "driver >= 580"),
        ("ort132_tensorrt", "tensorrt", NO_DRIVER_13, "CUDA 13 runtime missing (libcublas.so.13)", "'.[gpu]'"),
        (
            "ort132_tensorrt_preloaded",
            "tensorrt",
            NO_DRIVER_13,
            "TensorRT 10 missing (libnvinfer.so.10)",
            "'.[tensorrt]'",
        ),
        ("ort126_cuda", "cuda", NO_DRIVER_12, "CUDA 12 runtime missing (libcublasLt.so.12)", "'.[gpu-cu12]'"),
        ("ort126_cuda_preloaded", "cuda", NO_DRIVER_12, "no NVIDIA driver (libcuda.so.1 not found)", "driver >= 525"),
        ("ort126_tensorrt", "tensorrt", NO_DRIVER_12, "CUDA 12 runtime missing (libcublas.so.12)", "'.[gpu-cu12]'"),
        ("ort126_tensorrt_preloaded", "tensorrt", NO_DRIVER_12, "TensorRT 10 missing", "'.[tensorrt-cu12]'"),
        (
            "ort132_preload_without_pip_libraries",
            "cuda",
            NO_DRIVER_13,
            "CUDA 13 runtime missing (libcublasLt",
            "'.[gpu]'",
        ),
        (
            "issue_cuda13_build_on_older_driver",
            "cuda",
            DRIVER_12_4,
            "this build needs CUDA 13, the driver supports 12.4",
            "use the CUDA 12 extra: pip install -e '.[gpu-cu12]'",
        ),
        ("issue_cuda13_build_on_older_driver", "cuda", NO_DRIVER_13, "no NVIDIA driver", "driver >= 580"),
        ("issue_no_cuda_device", "cuda", DRIVER_13_0, "no NVIDIA GPU visible (CUDA error 100)", "CUDA_VISIBLE_DEVICES"),
    ],
)
def test_real_onnxruntime_texts_map_to_one_cause_line(name, alias, machine, problem, fix) -> None:
    cause = diagnose(alias, text(name), machine)
    line = cause.line()
    assert line.startswith(f"{alias}: {problem}") and fix in cause.fix
    assert "\n" not in line and "onnxruntime_src" not in line and "\x1b" not in line


def test_the_missing_library_is_read_from_dlopen_texts() -> None:
    assert missing_library(text("ort132_cuda")) == "libcublasLt.so.13"
    assert missing_library(text("ort132_cuda_preloaded")) == "libcuda.so.1"
    assert missing_library(text("issue_no_cuda_device")) is None


def test_the_fix_names_the_extra_of_the_build_s_cuda() -> None:
    assert gpu_extra(13) == "pip install -e '.[gpu]'" and gpu_extra(None) == "pip install -e '.[gpu]'"
    assert gpu_extra(12) == "pip install -e '.[gpu-cu12]'" and gpu_extra(12, tensorrt=True).endswith("[tensorrt-cu12]'")


def test_a_tensorrt_major_the_extras_do_not_pin_names_its_own_wheel() -> None:
    cause = diagnose("tensorrt", "libnvinfer.so.11: cannot open shared object file", NO_DRIVER_13)
    assert cause.line() == "tensorrt: TensorRT 11 missing (libnvinfer.so.11): pip install 'tensorrt-cu13-libs==11.*'"


def test_a_driver_older_than_cuda_12_asks_for_a_driver_update() -> None:
    old = Machine(build_cuda=13, driver_cuda=(11, 8), has_driver=True)
    cause = diagnose("cuda", text("issue_cuda13_build_on_older_driver"), old)
    assert cause.problem == "this build needs CUDA 13, the driver supports 11.8"
    assert cause.fix == "update the NVIDIA driver to >= 580"


def test_an_unknown_text_still_gives_one_line_with_its_first_line() -> None:
    cause = diagnose("cuda", "\n  some new failure\nsecond line", DRIVER_13_0)
    assert (
        cause.line()
        == "cuda: onnxruntime could not start it (some new failure): vista-edge doctor --providers cuda,cpu"
    )
    openvino = diagnose("openvino", "Cannot load library 'libopenvino_intel_npu_plugin.so'", DRIVER_13_0)
    assert (
        openvino.problem.startswith("onnxruntime could not start it on that device") and "openvino:NPU" in openvino.fix
    )


def test_a_cpu_build_is_told_it_is_not_the_gpu_build() -> None:
    dlopen = "/venv/onnxruntime/capi/libonnxruntime_providers_cuda.so: cannot open shared object file: No such file"
    cause = diagnose("cuda", dlopen, Machine(build="onnxruntime"))
    assert cause.problem == "libonnxruntime_providers_cuda.so missing: onnxruntime is not the GPU build"
    assert cause.fix == "pip install -e '.[gpu]'"


def test_ep_error_blocks_are_kept_and_everything_else_passes_on() -> None:
    printed = text("ort132_tensorrt_preloaded").split("\n", 1)[1]
    stdout = printed[: printed.index("[1;31m") - 1] if "[1;31m" in printed else printed
    blocks, rest = start_failures.ep_error_blocks("before\n" + stdout + "after\n")
    assert (
        len(blocks) == 1
        and blocks[0].startswith("EP Error ")
        and "Falling back to ['CPUExecutionProvider']" in blocks[0]
    )
    assert rest == "before\nafter\n"


def test_quiet_hides_onnxruntime_s_blocks_and_remembers_them(monkeypatch: pytest.MonkeyPatch) -> None:
    import onnxruntime as ort

    levels = []
    monkeypatch.setattr(ort, "set_default_logger_severity", levels.append)
    monkeypatch.setattr(start_failures, "_ERRORS", {})
    block = text("issue_no_cuda_device").split("\n", 1)[1]
    shown = io.StringIO()
    with redirect_stdout(shown), start_failures.quiet(["CUDAExecutionProvider", "CPUExecutionProvider"]):
        print("*************** EP Error ***************")
        print(block, end="")
        print("a line of someone else's")
    assert shown.getvalue() == "a line of someone else's\n"
    assert levels == [start_failures.ORT_FATAL, start_failures.ORT_ERROR]  # silent while opening, errors after
    assert "CUDA failure 100" in start_failures._ERRORS["CUDAExecutionProvider"]
    assert "CPUExecutionProvider" not in start_failures._ERRORS
