"""Pose-graph optimisation in a worker thread, so the live runtime never stalls on PGO.

NumPy / SciPy / CHOLMOD release the GIL in their heavy loops, so tracking keeps running while
the worker solves a snapshot; the result is merged back on the caller's thread by `poll()`.
"""

from __future__ import annotations

from collections.abc import Iterable
from concurrent.futures import Future, ThreadPoolExecutor

from vista_edge.posegraph.graph import PoseGraph
from vista_edge.posegraph.lm import LMParams, OptimizeReport
from vista_edge.posegraph.snapshot import OptimizationResult, optimize_snapshot


class AsyncOptimizer:
    """One optimisation at a time: submit() snapshots and starts it, poll() merges it when done."""

    def __init__(self, graph: PoseGraph, params: LMParams | None = None) -> None:
        self._graph = graph
        self._params = params or LMParams.realtime()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vista-pgo")
        self._future: Future[OptimizationResult] | None = None

    @property
    def busy(self) -> bool:
        return self._future is not None and not self._future.done()

    def submit(self, free: Iterable[int] | None = None) -> bool:
        """Start optimising a snapshot of the graph; False (nothing started) if one is still running."""
        if self._future is not None:
            return False
        snapshot = self._graph.snapshot(free)
        self._future = self._executor.submit(optimize_snapshot, snapshot, self._params)
        return True

    def poll(self) -> OptimizeReport | None:
        """Merge a finished optimisation into the graph and return its report; None while running or idle."""
        if self._future is None or not self._future.done():
            return None
        return self._merge()

    def wait(self) -> OptimizeReport | None:
        """Block until the running optimisation (if any) is merged."""
        if self._future is None:
            return None
        self._future.result()
        return self._merge()

    def _merge(self) -> OptimizeReport:
        future, self._future = self._future, None
        result = future.result()  # re-raises a worker error here, on the caller's thread
        self._graph.apply(result)
        return result.report

    def close(self) -> None:
        """Finish (and merge) any running optimisation, then stop the worker."""
        self.wait()
        self._executor.shutdown(wait=True)

    def __enter__(self) -> AsyncOptimizer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
