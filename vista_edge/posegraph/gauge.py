"""Which nodes an optimisation moves: the free set, its window, and a gauge per component.

A Sim(3) pose graph is invariant to one similarity applied to all its nodes, so a connected set
of free nodes with no fixed neighbour has 7 null directions; fixing its lowest node removes them
(GTSAM would need a prior; the official code leaves them to the damping).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from vista_edge.errors import GraphError


def free_mask(num_nodes: int, free: Iterable[int] | None) -> np.ndarray:
    """Boolean mask of the requested free nodes (None = all)."""
    mask = np.zeros(num_nodes, dtype=bool)
    if free is None:
        mask[:] = True
        return mask
    try:
        ids = np.fromiter((int(n) for n in free), dtype=np.int64)
    except (TypeError, ValueError):
        raise GraphError("free must be an iterable of integer node ids or None") from None
    if len(ids) and (ids.min() < 0 or ids.max() >= num_nodes):
        raise GraphError(f"free contains ids outside 0..{num_nodes - 1}: pass existing node ids")
    mask[ids] = True
    return mask


def fix_gauges(free: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray) -> np.ndarray:
    """`free` with the lowest node of every component that touches no fixed node (or no edge) made fixed.

    Components are taken over the edges with a free endpoint; a free node with no edge at all is
    also fixed (nothing determines it).
    """
    n = len(free)
    relevant = free[edge_a] | free[edge_b]
    a, b = edge_a[relevant], edge_b[relevant]
    adjacency = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, labels = connected_components(adjacency, directed=False)
    has_fixed = np.zeros(labels.max() + 1, dtype=bool)
    touched = np.zeros(n, dtype=bool)
    touched[a] = True
    touched[b] = True
    has_fixed[labels[touched & ~free]] = True
    out = free.copy()
    order = np.arange(n)
    # The lowest free node of each component without a fixed node becomes its gauge.
    candidates = order[free & ~has_fixed[labels]]
    _, first = np.unique(labels[candidates], return_index=True)
    out[candidates[first]] = False
    return out


def window(views: np.ndarray, first_view: int, extra_views: Iterable[int] = ()) -> np.ndarray:
    """Node ids of views ≥ first_view plus all nodes of `extra_views` (loop-related VIEWS, not nodes)."""
    extra = np.fromiter((int(v) for v in extra_views), dtype=np.int64)
    return np.flatnonzero((views >= first_view) | np.isin(views, extra))
