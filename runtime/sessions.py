"""onnxruntime sessions for an export folder: provider order, fallback warnings, contract checks.

Providers are tried in the caller's order with CPU always last, like RapidOCR's provider
config. onnxruntime silently drops a provider it cannot load (no CUDA libraries, no GPU);
we compare what the session really uses with what was asked and warn, naming the fix.
Corrupt or mismatching graphs raise ModelError instead of onnxruntime tracebacks.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import onnxruntime as ort

from vista_edge.contract import GraphEntry, TensorSpec, sha256_file
from vista_edge.errors import ModelError

LOG = logging.getLogger(__name__)

CPU = "CPUExecutionProvider"
PROVIDER_ALIASES = {
    "cpu": CPU,
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
    "trt": "TensorrtExecutionProvider",
}
DEFAULT_PROVIDERS = ("TensorrtExecutionProvider", "CUDAExecutionProvider", CPU)
_ORT_DTYPES = {"tensor(float)": "float32", "tensor(float16)": "float16", "tensor(int64)": "int64"}


def resolve_providers(requested: Sequence[str] | None = None) -> list[str]:
    """Requested names (full ORT names or cpu/cuda/tensorrt) -> available ones, in order, CPU last.

    Unknown names are a ModelError; known but unavailable ones are skipped with a warning.
    """
    available = set(ort.get_available_providers())
    names = []
    for name in DEFAULT_PROVIDERS if requested is None else requested:
        full = PROVIDER_ALIASES.get(name.lower(), name)
        if not full.endswith("ExecutionProvider"):
            raise ModelError(f"unknown execution provider {name!r}; use cpu, cuda, tensorrt or a full ORT name")
        if full not in available:
            if requested is not None:
                LOG.warning(
                    "%s is not available in this onnxruntime build; install onnxruntime-gpu for CUDA/TensorRT", full
                )
            continue
        if full not in names:
            names.append(full)
    if CPU in names:
        names.remove(CPU)
    return [*names, CPU]


def _check_io(kind: str, actual: Sequence, expected: Sequence[TensorSpec], path: Path) -> None:
    got = [(a.name, tuple(a.shape), _ORT_DTYPES.get(a.type, a.type)) for a in actual]
    want = [(t.name, tuple(t.shape), t.dtype) for t in expected]
    if got != want:
        raise ModelError(f"{path.name} {kind} {got} do not match the manifest {want}; re-export the model")


def session_options(threads: int | None = None) -> ort.SessionOptions:
    """Options every vista-edge session uses (the benchmark times exactly these).

    All graph optimisations (GELU/LayerNorm/MatMul+Add -> Gemm fusions, NCHWc conv layout)
    and sequential execution: the graphs are chains, parallel mode only adds scheduling.
    `threads` None lets onnxruntime use one thread per physical core. Flushing denormals
    (`session.set_denormal_as_zero`) and the onnxruntime.transformers fusions (SkipLayerNorm,
    BiasGelu; com.microsoft ops) measured no gain beyond noise on this CPU.
    """
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    if threads is not None:
        options.intra_op_num_threads = threads
    return options


def create_session(
    folder: Path,
    entry: GraphEntry,
    providers: Sequence[str],
    *,
    check_hash: bool = True,
    threads: int | None = None,
) -> ort.InferenceSession:
    """Open one graph of an export folder and check it against its manifest entry."""
    path = folder / entry.file
    if not path.is_file():
        raise ModelError(f"{path} is missing; the export folder is incomplete, re-run vista-export")
    if check_hash and sha256_file(path) != entry.sha256:
        raise ModelError(
            f"{path} does not match the sha256 in manifest.json (corrupt or replaced); re-run vista-export"
        )
    try:
        session = ort.InferenceSession(str(path), sess_options=session_options(threads), providers=list(providers))
    except Exception as err:  # onnxruntime raises its own untyped Fail/InvalidProtobuf errors
        first_line = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ModelError(f"onnxruntime cannot load {path} ({first_line}); re-run vista-export") from None
    used = session.get_providers()
    if used and providers and used[0] != providers[0]:
        LOG.warning(
            "%s runs on %s, not %s: check the GPU driver and CUDA/cuDNN libraries", path.name, used[0], providers[0]
        )
    _check_io("inputs", session.get_inputs(), entry.io.inputs, path)
    _check_io("outputs", session.get_outputs(), entry.io.outputs, path)
    return session
