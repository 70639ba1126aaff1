"""onnxruntime sessions for an export folder: provider plan, fallback messages, contract checks.

Providers come from `runtime.onnx.providers` (the one table of per-provider options), tried in the
caller's order with CPU always last, like RapidOCR's provider config. NVIDIA's pip libraries are
preloaded before the first session (`gpu_libraries.preload`). onnxruntime silently drops a
provider it cannot start (no GPU, no CUDA/TensorRT libraries) after printing raw log blocks; we
keep it quiet while sessions open, compare what each session really uses with what was asked,
and say in one line per provider why it did not start and how to fix it (`start_failures`).
Corrupt or mismatching graphs raise ModelError instead of onnxruntime tracebacks.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import onnxruntime as ort

from runtime.onnx import gpu_libraries, start_failures
from runtime.onnx.builds import check_single_build
from runtime.onnx.providers import CPU, ProviderChoice, ProviderPlan, as_choice, engine_cache_root, plan
from vista_edge.contract import GraphEntry, TensorSpec, sha256_file
from vista_edge.errors import ModelError

LOG = logging.getLogger("vista_edge.providers")

__all__ = ["CPU", "create_session", "plan_providers", "report_providers", "resolve_providers", "session_options"]

_ORT_DTYPES = {"tensor(float)": "float32", "tensor(float16)": "float16", "tensor(int64)": "int64"}


def plan_providers(
    providers: ProviderChoice | str | Sequence[str] | None, cache_dir: Path, *, create_caches: bool = True
) -> ProviderPlan:
    """The plan for this onnxruntime build; cache folders of the providers it has are created."""
    build = check_single_build()
    result = plan(as_choice(providers), ort.get_available_providers(), cache_dir, build[0] if build else "onnxruntime")
    if create_caches:
        for folder in result.cache_dirs:
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise ModelError(
                    f"cannot create the engine cache folder {folder} ({err.strerror}); "
                    "set a writable one with --provider-option tensorrt.cache_dir=DIR (or openvino.cache_dir=DIR)"
                ) from None
    return result


def resolve_providers(requested: ProviderChoice | str | Sequence[str] | None = None) -> list[str]:
    """Requested names (ORT names or tensorrt/cuda/openvino/cpu) -> the available ones in order, CPU last.

    Unknown names are a ConfigError; known but unavailable ones are skipped with a warning.
    """
    result = plan_providers(requested, engine_cache_root() / "unused", create_caches=False)
    for skipped in result.skipped:
        LOG.warning("%s skipped: %s", skipped.alias, skipped.reason)
    return result.names


def _check_io(kind: str, actual: Sequence, expected: Sequence[TensorSpec], path: Path) -> None:
    got = [(a.name, tuple(a.shape), _ORT_DTYPES.get(a.type, a.type)) for a in actual]
    want = [(t.name, tuple(t.shape), t.dtype) for t in expected]
    if got != want:
        raise ModelError(f"{path.name} {kind} {got} do not match the manifest {want}; re-export the model")


def session_options(threads: int | None = None, config: Mapping[str, Any] | None = None) -> ort.SessionOptions:
    """Options every vista-edge session uses (the benchmark times exactly these).

    All graph optimisations (GELU/LayerNorm/MatMul+Add -> Gemm fusions, NCHWc conv layout)
    and sequential execution: the graphs are chains, parallel mode only adds scheduling.
    `threads` None lets onnxruntime use one thread per physical core. Flushing denormals
    (`session.set_denormal_as_zero`) and the onnxruntime.transformers fusions (SkipLayerNorm,
    BiasGelu; com.microsoft ops) measured no gain beyond noise on this CPU. `config` holds the
    CPU rows of the options table: `intra_op_num_threads` and `session.*` config entries.
    """
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = start_failures.ORT_ERROR  # a provider's start-up chatter is diagnosed, not shown
    if threads is not None:
        options.intra_op_num_threads = threads
    for key, value in (config or {}).items():
        if key == "intra_op_num_threads":
            options.intra_op_num_threads = int(value)
        else:
            options.add_session_config_entry(key, str(value))
    return options


def create_session(
    folder: Path,
    entry: GraphEntry,
    providers: ProviderPlan | Sequence[str],
    *,
    check_hash: bool = True,
    threads: int | None = None,
) -> ort.InferenceSession:
    """Open one graph of an export folder with a provider plan (or plain ORT names), checked against its manifest."""
    path = folder / entry.file
    if not path.is_file():
        raise ModelError(f"{path} is missing; the export folder is incomplete, re-run vista-export")
    if check_hash and sha256_file(path) != entry.sha256:
        raise ModelError(
            f"{path} does not match the sha256 in manifest.json (corrupt or replaced); re-run vista-export"
        )
    if isinstance(providers, ProviderPlan):
        options = session_options(threads, providers.session_config)
        provider_list: list[Any] = [(name, dict(opts)) if opts else name for name, opts in providers.providers]
    else:
        options, provider_list = session_options(threads), list(providers)
    names = [p if isinstance(p, str) else p[0] for p in provider_list]
    gpu_libraries.preload()
    try:
        with start_failures.quiet(names):
            session = ort.InferenceSession(str(path), sess_options=options, providers=provider_list)
    except Exception as err:  # onnxruntime raises its own untyped Fail/InvalidProtobuf errors
        if provider_list in ([CPU], []):
            raise ModelError(f"onnxruntime cannot load {path} ({_first_line(err)}); re-run vista-export") from None
        # a provider that fails to start raises on some builds instead of falling back: CPU tells which it was
        start_failures.record(names, str(err))
        LOG.info("%s: onnxruntime could not open it with %s (%s); trying cpu", path.name, names, _first_line(err))
        return create_session(
            folder,
            entry,
            [CPU] if not isinstance(providers, ProviderPlan) else _cpu_only(providers),
            check_hash=False,
            threads=threads,
        )
    _check_io("inputs", session.get_inputs(), entry.io.inputs, path)
    _check_io("outputs", session.get_outputs(), entry.io.outputs, path)
    return session


def _first_line(err: Exception) -> str:
    return str(err).splitlines()[0] if str(err) else type(err).__name__


def _cpu_only(result: ProviderPlan) -> ProviderPlan:
    return ProviderPlan(((CPU, {}),), result.session_config)


def report_providers(result: ProviderPlan, used: Mapping[str, Sequence[str]]) -> list[str]:
    """Log which provider runs each graph (`used`: graph -> session.get_providers()) and why any was skipped.

    Returns the warning lines (also logged). A provider that is in the build but that a session
    did not take failed to start: one line per provider names the cause and the fix.
    """
    warnings = [f"{skipped.alias} skipped: {skipped.reason}" for skipped in result.skipped]
    build = None
    for name in result.names:
        missing = [graph for graph, providers in used.items() if name not in providers]
        if missing:
            build = build or (check_single_build() or ("onnxruntime",))[0]
            why = start_failures.cause(name, build)
            warnings.append(f"{why.alias} skipped for {', '.join(missing)}: {why.problem}: {why.fix}")
    for line in warnings:
        LOG.warning("%s", line)
    firsts = {graph: start_failures.alias_of(providers[0]) if providers else "?" for graph, providers in used.items()}
    if len(set(firsts.values())) == 1:
        LOG.info("providers: %s run on %s", ", ".join(firsts), next(iter(firsts.values())))
    else:
        LOG.info("providers: %s", ", ".join(f"{graph} on {alias}" for graph, alias in firsts.items()))
    return warnings
