"""Why a GPU execution provider could not start, as one line: the cause and the fix.

onnxruntime says why a provider did not start only in raw text: a dlopen error naming the
missing library ("libcublasLt.so.13: cannot open shared object file"), or a CUDA error from
its `cuda_call` ("CUDA failure 35: CUDA driver version is insufficient for CUDA runtime
version"). `diagnose` maps such a text, plus what the machine shows (the build's CUDA major,
the driver's CUDA version), to a `Cause` whose `line()` the doctor and the run print alike.
Pure functions on strings: the tests feed them the texts onnxruntime really prints.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DRIVER_FOR_CUDA = {12: 525, 13: 580}  # the oldest Linux driver that runs each CUDA major's runtime
_MISSING = re.compile(r"(lib[\w+-]+\.so(?:\.\d+)*): cannot open shared object file")
_CUDA_FAILURE = re.compile(r"CUDA failure (\d+): ([^;\n]+)")
_OTHER_FIX = {"openvino": "check the device (openvino:CPU, openvino:GPU, openvino:NPU) and its driver"}


@dataclass(frozen=True)
class Cause:
    """One provider's reason for not starting: `alias: problem: fix`."""

    alias: str
    problem: str
    fix: str

    def line(self) -> str:
        return f"{self.alias}: {self.problem}: {self.fix}"


@dataclass(frozen=True)
class Machine:
    """What the diagnosis may look at besides the error text (all optional: unknown is None)."""

    build: str = "onnxruntime-gpu"  # the installed onnxruntime distribution
    build_cuda: int | None = None  # the CUDA major the build was made for (13 for onnxruntime-gpu 1.27+)
    driver_cuda: tuple[int, int] | None = None  # the newest CUDA the driver runs; None: no libcuda.so.1
    has_driver: bool = False


def gpu_extra(build_cuda: int | None, tensorrt: bool = False) -> str:
    """The install command that brings the libraries of this CUDA major."""
    name = ("tensorrt" if tensorrt else "gpu") + ("-cu12" if build_cuda == 12 else "")
    return f"pip install -e '.[{name}]'"


def missing_library(text: str) -> str | None:
    """The first library a dlopen error names as not found (`libcudart.so.13`), or None."""
    found = _MISSING.search(text)
    return found.group(1) if found else None


def _major(library: str) -> int | None:
    digits = re.search(r"\.so\.(\d+)", library)
    return int(digits.group(1)) if digits else None


def library_cause(alias: str, library: str, machine: Machine) -> Cause:
    """A missing shared library -> what it belongs to and which extra brings it."""
    name = library.split(".so")[0]
    major = _major(library)
    if name == "libcuda":
        return Cause(alias, f"no NVIDIA driver ({library} not found)", _driver_fix(machine))
    if name.startswith("libonnxruntime_providers"):
        return Cause(alias, f"{library} missing: {machine.build} is not the GPU build", gpu_extra(machine.build_cuda))
    if name.startswith(("libnvinfer", "libnvonnxparser")):
        version = f"TensorRT {major}" if major else "TensorRT"
        if major and major != 10:  # a newer onnxruntime than the tensorrt extras were pinned for
            wheel = f"tensorrt-cu{machine.build_cuda or 13}-libs=={major}.*"
            return Cause(alias, f"{version} missing ({library})", f"pip install '{wheel}'")
        return Cause(alias, f"{version} missing ({library})", gpu_extra(machine.build_cuda, tensorrt=True))
    if name.startswith("libcudnn"):
        return Cause(alias, f"cuDNN {major or 9} missing ({library})", gpu_extra(machine.build_cuda))
    if name.startswith(("libcublas", "libcudart", "libcurand", "libcufft", "libnvrtc", "libnvJitLink")):
        cuda = machine.build_cuda if name in ("libcurand", "libcufft") else major
        runtime = f"CUDA {cuda} runtime" if cuda else "CUDA runtime"
        return Cause(alias, f"{runtime} missing ({library})", gpu_extra(cuda or machine.build_cuda))
    return Cause(alias, f"{library} missing", f"reinstall the GPU build: {gpu_extra(machine.build_cuda)}")


def _driver_fix(machine: Machine) -> str:
    need = DRIVER_FOR_CUDA.get(machine.build_cuda or 0)
    driver = f"NVIDIA driver >= {need}" if need else "the NVIDIA driver"
    return f"install {driver} on a machine with an NVIDIA GPU, or run on the CPU: --providers cpu"


def cuda_failure_cause(alias: str, code: int, message: str, machine: Machine) -> Cause:
    """A CUDA runtime error at start -> no driver, a driver too old for the build, or no GPU."""
    if code == 35 or "insufficient" in message:
        if not machine.has_driver:
            return Cause(alias, "no NVIDIA driver (libcuda.so.1 not found)", _driver_fix(machine))
        unknown = Cause(alias, f"CUDA error {code}: {message.strip()}", _driver_fix(machine))
        return too_old_driver(alias, machine) or unknown
    if code == 100 or "no CUDA-capable device" in message:
        return Cause(
            alias,
            f"no NVIDIA GPU visible (CUDA error {code})",
            "check nvidia-smi and CUDA_VISIBLE_DEVICES, or run on the CPU: --providers cpu",
        )
    return Cause(alias, f"CUDA error {code}: {message.strip()}", "check nvidia-smi; vista-edge doctor shows more")


def too_old_driver(alias: str, machine: Machine) -> Cause | None:
    """The build needs a newer CUDA major than the driver runs (a CUDA 13 build on a 12.x driver)."""
    if machine.driver_cuda is None or machine.build_cuda is None or machine.driver_cuda[0] >= machine.build_cuda:
        return None
    driver = f"{machine.driver_cuda[0]}.{machine.driver_cuda[1]}"
    if machine.driver_cuda[0] == 12:
        fix = f"use the CUDA 12 extra: {gpu_extra(12)} (or update the driver to >= {DRIVER_FOR_CUDA[13]})"
    else:
        fix = f"update the NVIDIA driver to >= {DRIVER_FOR_CUDA.get(machine.build_cuda, DRIVER_FOR_CUDA[13])}"
    return Cause(alias, f"this build needs CUDA {machine.build_cuda}, the driver supports {driver}", fix)


def diagnose(alias: str, text: str, machine: Machine) -> Cause:
    """The cause of `alias` not starting, from onnxruntime's error text (or a dlopen error) and the machine."""
    library = missing_library(text)
    if library is not None:
        return library_cause(alias, library, machine)
    failure = _CUDA_FAILURE.search(text)
    if failure is not None:
        return cuda_failure_cause(alias, int(failure.group(1)), failure.group(2), machine)
    first = next((line.strip() for line in text.splitlines() if line.strip()), "no reason given")[:160]
    if alias not in ("cuda", "tensorrt"):
        return Cause(alias, f"onnxruntime could not start it on that device ({first})", _OTHER_FIX.get(alias, "-"))
    old = too_old_driver(alias, machine)
    if old is not None:
        return old
    if not machine.has_driver:
        return Cause(alias, "no NVIDIA driver (libcuda.so.1 not found)", _driver_fix(machine))
    return Cause(alias, f"onnxruntime could not start it ({first})", f"vista-edge doctor --providers {alias},cpu")
