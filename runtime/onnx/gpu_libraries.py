"""NVIDIA's libraries for onnxruntime-gpu: preloaded from pip before the first session, probed when one fails.

The `gpu` extras install CUDA, cuDNN and TensorRT as NVIDIA's pip wheels (`nvidia-cublas`,
`nvidia-cudnn-cu13`, `tensorrt-cu13-libs`, …), which the dynamic loader does not search. So
before the first session `preload()` loads them by path (`onnxruntime.preload_dlls()` for
CUDA and cuDNN; the `tensorrt_libs` package's `libnvinfer*` ourselves): the provider libraries
that onnxruntime opens later find them already in the process, with no LD_LIBRARY_PATH. A
library that is not in pip's folders is loaded by name, so a system CUDA still works.

When a provider does not start, onnxruntime prints the reason only into its own log. `probe()`
opens the provider's library the way onnxruntime does and returns dlopen's error text, which
names the missing library; `machine()` adds the build's CUDA major and the driver's version.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import io
import os
import warnings
from functools import cache
from pathlib import Path

from runtime.onnx.provider_causes import Machine

PROVIDER_LIBRARY = {"cuda": "libonnxruntime_providers_cuda.so", "tensorrt": "libonnxruntime_providers_tensorrt.so"}
TENSORRT_LIBRARIES = ("libnvinfer.so.10", "libnvinfer_plugin.so.10", "libnvonnxparser.so.10")


@cache
def preload() -> tuple[str, ...]:
    """Load NVIDIA's pip libraries once, before the first session; returns what failed to load.

    A no-op on builds without CUDA. onnxruntime's own report (printed lines) is kept, not shown:
    a library that is missing is diagnosed when a provider does not start.
    """
    import onnxruntime as ort

    if "CUDAExecutionProvider" not in ort.get_available_providers() or not hasattr(ort, "preload_dlls"):
        return ()
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            ort.preload_dlls()
        except (OSError, RuntimeError) as err:  # a broken install: the provider probe will say what is missing
            print(f"Failed to load: {err}")
    failed = [line for line in printed.getvalue().splitlines() if line.startswith("Failed to load")]
    return (*failed, *_preload_tensorrt())


def _preload_tensorrt() -> list[str]:
    """TensorRT's pip libraries (package `tensorrt_libs`), loaded by path if that wheel is installed."""
    spec = importlib.util.find_spec("tensorrt_libs")
    if spec is None or not spec.submodule_search_locations:
        return []
    folder = Path(next(iter(spec.submodule_search_locations)))
    failed = []
    for name in TENSORRT_LIBRARIES:
        if (folder / name).is_file():
            try:
                ctypes.CDLL(str(folder / name), mode=os.RTLD_GLOBAL)
            except OSError as err:
                failed.append(f"Failed to load {name}: {err}")
    return failed


def probe(alias: str) -> str:
    """dlopen's error for the provider's library ('' when it loads): the same text onnxruntime logs."""
    import onnxruntime as ort

    name = PROVIDER_LIBRARY.get(alias)
    if name is None:
        return ""
    folder = Path(ort.__file__).parent / "capi"
    try:
        ctypes.CDLL(str(folder / "libonnxruntime_providers_shared.so"), mode=os.RTLD_GLOBAL)
        ctypes.CDLL(str(folder / name))
    except OSError as err:
        return str(err)
    return ""


def build_cuda_major() -> int | None:
    """The CUDA major this onnxruntime build was made for (from its build info), or None."""
    try:
        from onnxruntime.capi import build_and_package_info as info
    except ImportError:
        return None
    version = str(getattr(info, "cuda_version", "") or "")
    return int(version.split(".")[0]) if version.split(".")[0].isdigit() else None


def driver() -> tuple[bool, tuple[int, int] | None]:
    """Whether the NVIDIA driver (libcuda.so.1) loads, and the newest CUDA it runs (cuDriverGetVersion)."""
    try:
        libcuda = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return False, None
    version = ctypes.c_int(0)
    if libcuda.cuDriverGetVersion(ctypes.byref(version)) != 0:
        return True, None
    return True, (version.value // 1000, (version.value % 1000) // 10)


def machine(build: str) -> Machine:
    """What the cause of a provider failure depends on, beside its error text."""
    has_driver, driver_cuda = driver()
    return Machine(build=build, build_cuda=build_cuda_major(), driver_cuda=driver_cuda, has_driver=has_driver)
