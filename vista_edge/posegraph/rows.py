"""Per-row batch work of the solver, split over a few threads on large graphs.

NumPy releases the GIL inside its array kernels, so the per-edge arithmetic of a big graph
(residuals, Jacobians, group Schur complements, pose updates) runs on the cores the CHOLMOD
factorisation uses anyway. Small batches, the windowed optimisations that run beside tracking,
stay on the calling thread.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import cache

import numpy as np

#: Batches with fewer rows run on the calling thread (a hand-off costs ~0.1 ms, 4096 rows ~2 ms of work).
PARALLEL_MIN_ROWS = 4096

#: At most this many threads (also CHOLMOD's BLAS threads), so that a robot's other work keeps cores.
MAX_WORKERS = 4

WORKERS = max(1, min(MAX_WORKERS, len(os.sched_getaffinity(0))))


@cache
def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=WORKERS, thread_name_prefix="vista-pgo")


# A forked child (the live runtime's keyframe process) inherits the pool without its threads:
# it must make its own, or its first large optimisation would wait forever.
os.register_at_fork(after_in_child=_pool.cache_clear)


def map_rows(work: Callable[[slice], np.ndarray | tuple[np.ndarray, ...]], rows: int):
    """`work` on contiguous row ranges covering range(rows), results concatenated along axis 0.

    `work(rows_slice)` returns an array or a tuple of arrays with one row per input row;
    it must be pure (it runs concurrently with itself on other ranges).
    """
    if rows < PARALLEL_MIN_ROWS or WORKERS == 1:
        return work(slice(0, rows))
    bounds = np.linspace(0, rows, WORKERS + 1).astype(int)
    parts = list(_pool().map(work, [slice(lo, hi) for lo, hi in itertools.pairwise(bounds)]))
    if isinstance(parts[0], tuple):
        return tuple(np.concatenate(items) for items in zip(*parts, strict=True))
    return np.concatenate(parts)
