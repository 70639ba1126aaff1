"""Each graph on each execution provider, timed interleaved, with its error against the CPU provider.

Providers are timed run by run in turn (cpu, cuda, cpu, cuda, …), not one after the other, so
that load from other processes falls on all of them alike: on a shared machine a block timed
alone can be 1.5x off in either direction. `doctor` prints the result; the benchmark
(`benchmarks/frontend.py`) does the same at full size.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vista_edge.contract import DECODER, ENCODER, POINT_HEAD, ROLES


@dataclass(frozen=True)
class Timing:
    """One graph on one provider: the median of the timed runs and the max relative error against CPU."""

    provider: str
    graph: str
    runs_on: str
    median_ms: float
    max_error: float | None  # None for the CPU provider itself (the reference)


def relative_error(value: Any, reference: Any) -> float:
    scale = float(np.abs(reference).max())
    return float(np.abs(np.asarray(value, np.float64) - reference).max() / (scale if scale > 0 else 1.0))


def sample_feeds(sessions: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """One input per graph: a textured view, its tokens, and the decoder's hidden states (CPU provider)."""
    from vista_edge.preprocess import normalize

    y, x = np.mgrid[0:224, 0:224].astype(np.float64)
    views = [
        np.stack([np.sin(x / (9 + s)) * np.cos(y / 13), np.cos((x + y) / (17 - s)), np.sin(np.hypot(x, y) / 11)], -1)
        for s in (0, 3)
    ]
    images = [normalize(np.round((v * 0.4 + 0.5) * 255).astype(np.uint8)) for v in views]
    tokens = [sessions[ENCODER].run(None, {"image": image})[0] for image in images]
    decoded = sessions[DECODER].run(None, {"tokens_i": tokens[0], "tokens_j": tokens[1]})
    names = [output.name for output in sessions[DECODER].get_outputs()]
    return {
        ENCODER: {"image": images[0]},
        DECODER: {"tokens_i": tokens[0], "tokens_j": tokens[1]},
        POINT_HEAD: {"tokens": tokens[0], "hidden": decoded[names.index("hidden_ij")]},
    }


def interleaved(
    sessions: Mapping[str, Mapping[str, Any]],
    feeds: Mapping[str, Mapping[str, Any]],
    repeat: int,
    clock: Callable[[], float] = time.perf_counter,
) -> tuple[dict[tuple[str, str], list[Any]], dict[tuple[str, str], list[float]]]:
    """Per (provider, graph): the warm-up's outputs and the ms of `repeat` runs, providers taking turns.

    `sessions` maps provider -> graph -> session. The warm-up run also builds TensorRT engines.
    """
    outputs: dict[tuple[str, str], list[Any]] = {}
    times: dict[tuple[str, str], list[float]] = {(p, g): [] for p in sessions for g in ROLES}
    for graph in ROLES:
        for provider, by_graph in sessions.items():
            outputs[provider, graph] = by_graph[graph].run(None, feeds[graph])
        for _ in range(repeat):
            for provider, by_graph in sessions.items():
                start = clock()
                by_graph[graph].run(None, feeds[graph])
                times[provider, graph].append(1000.0 * (clock() - start))
    return outputs, times


def timings(
    sessions: Mapping[str, Mapping[str, Any]],
    feeds: Mapping[str, Mapping[str, Any]],
    repeat: int,
    reference: str = "cpu",
    clock: Callable[[], float] = time.perf_counter,
) -> list[Timing]:
    """`interleaved`, as rows: median ms and the max relative error of every output against `reference`."""
    from runtime.onnx.start_failures import alias_of

    outputs, times = interleaved(sessions, feeds, repeat, clock)
    rows = []
    for provider, by_graph in sessions.items():
        for graph in ROLES:
            error = None
            if provider != reference:
                pairs = zip(outputs[provider, graph], outputs[reference, graph], strict=True)
                error = max(relative_error(value, ref) for value, ref in pairs)
            runs_on = alias_of(by_graph[graph].get_providers()[0])
            rows.append(Timing(provider, graph, runs_on, float(np.median(times[provider, graph])), error))
    return rows
