"""Which onnxruntime build is installed: exactly one of the extras cpu / gpu / openvino, or a clear error.

onnxruntime's builds (onnxruntime, onnxruntime-gpu, onnxruntime-openvino, -directml, …) all ship
the same `onnxruntime` module; installed together, one silently overwrites the other's files
(the CPU one shadows the GPU one). Distributions are read with `importlib.metadata`, so the check
costs no onnxruntime import and runs before anything starts.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import re
from collections.abc import Iterable
from typing import Any

from vista_edge.errors import VistaEdgeError


class InstallError(VistaEdgeError):
    """The Python environment has no onnxruntime, or more than one build of it."""


EXTRA_OF_BUILD = {"onnxruntime": "cpu", "onnxruntime-gpu": "gpu", "onnxruntime-openvino": "openvino"}
_NOT_BUILDS = ("extensions", "genai", "tools")  # onnxruntime-* helper packages that are not a runtime


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def is_onnxruntime_build(name: str) -> bool:
    """onnxruntime, onnxruntime-gpu, -openvino, -directml, -qnn, ort-nightly…: each ships the `onnxruntime` module."""
    name = _normalise(name)
    if name == "onnxruntime" or name.startswith("ort-nightly"):
        return True
    return name.startswith("onnxruntime-") and not any(word in name for word in _NOT_BUILDS)


def installed_builds(distributions: Iterable[Any] | None = None) -> list[tuple[str, str]]:
    """(distribution name, version) of every onnxruntime build installed, sorted, each once."""
    found = {}
    for dist in importlib.metadata.distributions() if distributions is None else distributions:
        name = dist.metadata["Name"] or ""
        if is_onnxruntime_build(name):
            found.setdefault(_normalise(name), dist.version)
    return sorted(found.items())


def check_single_build(distributions: Iterable[Any] | None = None) -> tuple[str, str] | None:
    """The one installed build; `InstallError` when two share the `onnxruntime` module or none is there."""
    builds = installed_builds(distributions)
    if len(builds) > 1:
        names = ", ".join(f"{name} {version}" for name, version in builds)
        raise InstallError(
            f"{len(builds)} onnxruntime builds are installed together ({names}) and overwrite each other's "
            f"onnxruntime module: pip uninstall -y {' '.join(name for name, _ in builds)}, then reinstall one: "
            "pip install -e '.[cpu]' (or '.[gpu]', '.[openvino]')"
        )
    if builds:
        return builds[0]
    if distributions is None and importlib.util.find_spec("onnxruntime") is not None:
        return None  # built from source or installed without metadata: nothing to compare
    raise InstallError(
        "no onnxruntime is installed: pip install -e '.[cpu]' (or '.[gpu]' for NVIDIA, '.[gpu-cu12]' with a driver "
        "older than 580, '.[openvino]' for Intel; on a Jetson JetPack's onnxruntime-gpu wheel, see the README)"
    )
