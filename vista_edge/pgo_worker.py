"""When and where pose-graph optimisation runs: in the caller's thread, or in a worker thread.

Synchronous runs optimise the backend and copy the poses back at once. Background runs
(live mode) hand a snapshot to `vista_edge.posegraph.AsyncOptimizer`'s worker thread; the
pipeline keeps adding keyframes meanwhile, and `merge_finished()` at the next step folds the
result in (nodes added meanwhile move rigidly with the node they hang from). A run is counted,
and the loop edges it covered are reported (`loops_merged`), only when its result is merged.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any

from vista_edge.mapping import ViewGraph

if TYPE_CHECKING:  # the backend is imported only when a graph is optimised
    from vista_edge.posegraph import OutlierModel


class PgoScheduler:
    """Runs the backend's optimisation for a `ViewGraph`; tracks run count and duration."""

    def __init__(self, graph: ViewGraph, *, background: bool = False, outliers: OutlierModel | None = None) -> None:
        self.graph = graph
        self.outliers = outliers  # None: plain least squares (the official cost)
        self.runs = 0
        self.last_seconds = 0.0
        self.edges_at_last_full_run = 0
        self.loops_merged = 0  # loop edges accepted before the newest merged run started
        self._async: Any = None
        self._started = 0.0
        self._loops_submitted = 0
        self._full_submitted = False
        self._edges_submitted = 0
        if background and graph.backend is not None:
            from vista_edge.posegraph import AsyncOptimizer, LMParams

            self._async = AsyncOptimizer(graph.backend, dataclasses.replace(LMParams.realtime(), outliers=outliers))

    @property
    def busy(self) -> bool:
        return self._async is not None and self._async.busy

    def run(self, free_nodes: list[int] | None, *, loops: int = 0) -> bool:
        """Optimise the free nodes (None = all); in background mode only start it.

        `loops` is the count of loop edges in the graph now. Returns False when nothing
        started because a background run is still going (the caller retries later).
        """
        backend = self.graph.backend
        if backend is None:
            return False
        edges = self.graph.edge_count
        free = None if free_nodes is None else self.graph.backend_ids(free_nodes)
        if self._async is not None and not self._async.submit(free):
            return False
        self._started = time.perf_counter()
        self._loops_submitted, self._full_submitted, self._edges_submitted = loops, free_nodes is None, edges
        if self._async is None:
            robust = {} if self.outliers is None else {"outliers": self.outliers}
            backend.optimize(free=free, **robust)
            self.graph.pull_poses()
            self._finished(self._started)
        return True

    def _finished(self, start: float) -> None:
        self.last_seconds = time.perf_counter() - start
        self.runs += 1
        self.loops_merged = max(self.loops_merged, self._loops_submitted)
        if self._full_submitted:
            self.edges_at_last_full_run = self._edges_submitted

    def merge_finished(self) -> bool:
        """Fold in a finished background run; True when poses changed."""
        if self._async is None or self._async.poll() is None:
            return False
        self.graph.pull_poses()
        self._finished(self._started)
        return True

    def wait(self) -> None:
        """Block until a background run has finished and merged."""
        if self._async is not None and self._async.wait() is not None:
            self.graph.pull_poses()
            self._finished(self._started)

    def close(self) -> None:
        """Stop the worker thread (after merging a running optimisation)."""
        if self._async is not None:
            self.wait()
            self._async.close()
