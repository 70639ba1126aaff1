"""Sparse Cholesky of the core system in NumPy/SciPy: nested-dissection order and dense fronts.

The core of a loop-heavy pose graph is a "thick ring": the views of every lap around the same
place are tied together by loop passes, so a minimum-degree order (SuperLU's) fills it almost
densely, while cutting the ring at a few places leaves small separators. This module

1. orders the core's NODE graph (7x smaller than the scalar one) by nested dissection with
   breadth-first level sets as separators (George 1973: from a pseudo-peripheral node, the level
   set that best balances the two sides, picked among the middle levels), down to leaves of
   `LEAF_NODES` nodes;
2. factorises multifrontally (Duff & Reid 1983; Liu 1992, "The multifrontal method"): every
   separator or leaf is one supernode whose front [its columns, the ancestors it reaches] is a
   dense matrix; children's update matrices are added in (extend-add), then one dense Cholesky,
   one triangular solve and one symmetric rank-k update, all LAPACK/BLAS through NumPy/SciPy.

The symbolic part (order, supernodes, structures) is computed once per problem; each
factorisation is a loop over a few hundred supernodes doing BLAS-3 work, so SciPy's own
OpenBLAS does the flops on every platform it ships wheels for (x86_64 and aarch64).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, shortest_path
from threadpoolctl import ThreadpoolController

#: Subgraphs of at most this many nodes become one dense leaf front.
LEAF_NODES = 24


@cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """NumPy's BLAS on one thread: the fronts are a few hundred unknowns wide, and on a busy 2-core
    machine OpenBLAS threads spin against each other (measured: a 455-wide Cholesky 0.1 s threaded,
    6 ms on one thread, load average 8)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


class NotPositiveDefiniteError(Exception):
    """A front's pivot block is not positive definite."""


def nested_dissection(adjacency: sp.csr_matrix) -> np.ndarray:
    """Fill-reducing order of a symmetric node graph (CSR pattern, diagonal ignored): node at each position."""
    n = adjacency.shape[0]
    graph = sp.csr_matrix((np.ones(adjacency.nnz), adjacency.indices, adjacency.indptr), shape=(n, n))
    order: list[np.ndarray] = []
    _dissect(graph, np.arange(n), order)
    return np.concatenate(order) if order else np.zeros(0, dtype=np.int64)


def _dissect(graph: sp.csr_matrix, nodes: np.ndarray, order: list[np.ndarray]) -> None:
    """Append `nodes` to `order`: both sides of a separator first (recursively), the separator last."""
    if len(nodes) <= LEAF_NODES:
        order.append(nodes)
        return
    sub = graph[nodes][:, nodes]
    count, label = connected_components(sub, directed=False)
    if count > 1:
        for c in range(count):
            _dissect(graph, nodes[label == c], order)
        return
    start = int(np.argmax(shortest_path(sub, unweighted=True, indices=0)))  # pseudo-peripheral
    level = shortest_path(sub, unweighted=True, indices=start).astype(np.int64)
    sizes = np.bincount(level)
    if len(sizes) < 3:
        order.append(nodes)  # too dense to cut: one front
        return
    below = np.cumsum(sizes) - sizes  # nodes on the near side of each level
    above = len(nodes) - below - sizes
    # Among the middle levels, the smallest separator that keeps the larger side within 70 %.
    candidates = np.flatnonzero((np.maximum(below, above) <= 0.7 * len(nodes)) & (below > 0) & (above > 0))
    if len(candidates) == 0:
        candidates = np.array([int(np.argmin(np.abs(below - above)))])
    cut = int(candidates[np.argmin(sizes[candidates])])
    if sizes[cut] > 0.5 * len(nodes):
        order.append(nodes)
        return
    _dissect(graph, nodes[level < cut], order)
    _dissect(graph, nodes[level > cut], order)
    order.append(nodes[level == cut])


@dataclass(frozen=True)
class _Supernode:
    start: int  # first scalar column
    stop: int
    structure: np.ndarray  # scalar rows below the pivot block (sorted, all ≥ stop)
    parent: int  # supernode that receives the update matrix (-1 = root)
    extend: np.ndarray  # positions of `structure` inside the parent's front


class FrontalCholesky:
    """Symbolic analysis of a block pattern (already in elimination order) and numeric factorisations.

    `indptr`/`indices`: the symmetric node-level pattern (CSR, with diagonal) in elimination order;
    `supernode_starts`: first node of every supernode (ascending, children before parents);
    `block`: unknowns per node.
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, supernode_starts: np.ndarray, block: int) -> None:
        nodes = len(indptr) - 1
        bounds = np.r_[supernode_starts, nodes].astype(np.int64)
        owner = np.repeat(np.arange(len(bounds) - 1), np.diff(bounds))
        lanes = np.arange(block)
        node_structures: list[np.ndarray] = []
        parents = np.full(len(bounds) - 1, -1)
        children: list[list[int]] = [[] for _ in range(len(bounds) - 1)]
        for t in range(len(bounds) - 1):
            lo, hi = bounds[t], bounds[t + 1]
            adjacent = indices[indptr[lo] : indptr[hi]]
            parts = [adjacent[adjacent >= hi]] + [node_structures[c] for c in children[t]]
            structure = np.unique(np.concatenate(parts))
            structure = structure[structure >= hi]
            node_structures.append(structure)
            if len(structure):
                parents[t] = owner[structure[0]]
                children[parents[t]].append(t)
        self.supernodes: list[_Supernode] = []
        for t in range(len(bounds) - 1):
            lo, hi = bounds[t], bounds[t + 1]
            rows = (node_structures[t][:, None] * block + lanes).reshape(-1)
            extend = np.zeros(0, dtype=np.int64)
            if parents[t] >= 0:
                p_lo, p_hi = bounds[parents[t]], bounds[parents[t] + 1]
                front = np.r_[np.arange(p_lo, p_hi), node_structures[parents[t]]]
                extend = (np.searchsorted(front, node_structures[t])[:, None] * block + lanes).reshape(-1)
            self.supernodes.append(_Supernode(lo * block, hi * block, rows, int(parents[t]), extend))
        self.size = nodes * block
        self.flops = sum(_front_flops(s.stop - s.start, len(s.structure)) for s in self.supernodes)
        self._factors: list[tuple[np.ndarray, np.ndarray]] = []

    def factorize(self, H: sp.csr_matrix) -> None:
        """L Lᵀ = H (symmetric, CSR, in elimination order); raises NotPositiveDefiniteError."""
        with single_threaded_blas():
            self._factorize(H)

    def _factorize(self, H: sp.csr_matrix) -> None:
        position = np.full(self.size, -1)
        pending: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        factors = []
        for t, s in enumerate(self.supernodes):
            k = s.stop - s.start
            front_rows = np.r_[np.arange(s.start, s.stop), s.structure]
            position[front_rows] = np.arange(len(front_rows))
            rows = H[s.start : s.stop]
            local_row = np.repeat(np.arange(k), np.diff(rows.indptr))
            local_col = position[rows.indices]
            keep = local_col >= 0  # columns of descendants were assembled in their own fronts
            position[front_rows] = -1
            F = np.zeros((len(front_rows), len(front_rows)))
            F[local_col[keep], local_row[keep]] = rows.data[keep]  # lower part of the pivot columns
            for extend, update in pending.pop(t, ()):
                F[np.ix_(extend, extend)] += update
            try:
                L11 = sla.cholesky(F[:k, :k], lower=True, check_finite=False)
            except sla.LinAlgError as error:
                raise NotPositiveDefiniteError(str(error)) from error
            L21 = sla.solve_triangular(L11, F[k:, :k].T, lower=True, check_finite=False).T
            factors.append((L11, L21))
            if s.parent >= 0:
                update = sla.blas.dsyrk(-1.0, L21, beta=1.0, c=F[k:, k:], lower=1)  # lower triangle only
                pending.setdefault(s.parent, []).append((s.extend, update))
        self._factors = factors

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """x with L Lᵀ x = rhs, for the last factorisation."""
        with single_threaded_blas():
            return self._solve(rhs)

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        x = np.array(rhs, dtype=float)
        for s, (L11, L21) in zip(self.supernodes, self._factors, strict=True):
            y = sla.solve_triangular(L11, x[s.start : s.stop], lower=True, check_finite=False)
            x[s.start : s.stop] = y
            if len(s.structure):
                x[s.structure] -= L21 @ y
        for s, (L11, L21) in zip(reversed(self.supernodes), reversed(self._factors), strict=True):
            z = x[s.start : s.stop]
            if len(s.structure):
                z = z - L21.T @ x[s.structure]
            x[s.start : s.stop] = sla.solve_triangular(L11, z, lower=True, trans="T", check_finite=False)
        return x


def _front_flops(k: int, m: int) -> float:
    """Flops of one front: Cholesky of k, triangular solve of m x k, rank-k update of m x m."""
    return k**3 / 3.0 + m * k * k + m * m * k


def analyze(indptr: np.ndarray, indices: np.ndarray, block: int) -> tuple[np.ndarray, FrontalCholesky]:
    """(node order, symbolic factorisation in that order) for a symmetric block pattern (CSR, with diagonal)."""
    nodes = len(indptr) - 1
    pattern = sp.csr_matrix((np.ones(len(indices)), indices, indptr), shape=(nodes, nodes))
    order: list[np.ndarray] = []
    graph = sp.csr_matrix((np.ones(pattern.nnz), pattern.indices, pattern.indptr), shape=(nodes, nodes))
    _dissect(graph, np.arange(nodes), order)
    node_order = np.concatenate(order)
    starts = np.cumsum([0] + [len(part) for part in order[:-1]])
    rank = np.empty(nodes, dtype=np.int64)
    rank[node_order] = np.arange(nodes)
    permuted = pattern[node_order][:, node_order].tocsr()
    permuted.sort_indices()
    return node_order, FrontalCholesky(permuted.indptr, permuted.indices, starts[[len(p) > 0 for p in order]], block)
