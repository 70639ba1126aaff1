"""Which free nodes the normal equations eliminate before factorising, and the index maps to do it.

A ViSTA graph has one node per view per pass: every node after a view's first has exactly two
edges (its pass' pose edge and its scale edge), so ~85 % of the unknowns sit on short paths
between the views' first nodes. Such a node set P is eliminated exactly (static condensation,
the Schur complement S = H_CC - H_CP H_PP⁻¹ H_PC): only the "core" C is factorised sparsely.

Eliminated are the connected groups of one or two free nodes that each have at most two distinct
free neighbours (so a group has at most two core neighbours and its H_PP is one dense 7x7 or
14x14 block). Every group gets its rows of H over its slots [its m nodes, its two core neighbours]
(m + 2 slots of 7); everything else of H is summed into the core.
All maps are built once per optimisation; each iteration is a few sparse-times-dense products.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

BLOCK = 7
CORE_SLOTS = 2  # core neighbours per eliminated group, padded with -1

#: Per-edge block terms of H: (row endpoint, column endpoint, sign); ∂r/∂δ_a = -∂r/∂δ_b.
_EDGE_TERMS = ((0, 0, 1.0), (1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0))


@dataclass(frozen=True)
class EliminatedGroups:
    """The eliminated groups of one size m (G groups) and how edges and Schur blocks reach them.

    `nodes` (G, m) free ids; `core` (G, 2) core ids of the neighbours (-1 = none); `edge_scatter`
    (G·m·(m+2), E) sums the signed per-edge blocks into the groups' rows [H_PP, H_PC] (block-row-major;
    the core-core terms of a group's edges go to the core directly);
    `schur_to_core` (core blocks, G·4) adds their 2x2-slot Schur complements into the core matrix.
    """

    m: int
    nodes: np.ndarray
    core: np.ndarray
    edge_scatter: sp.csr_matrix
    schur_to_core: sp.csr_matrix

    def __len__(self) -> int:
        return len(self.nodes)


@dataclass(frozen=True)
class EliminationPlan:
    """Core nodes (free ids, in core order), the core block pattern (BSR) and the eliminated groups."""

    core_nodes: np.ndarray
    core_indptr: np.ndarray
    core_indices: np.ndarray
    core_edge_scatter: sp.csr_matrix  # (core blocks, E): signed per-edge blocks into the core matrix
    core_diagonal_blocks: np.ndarray  # (C,) block index of each core node's diagonal block
    groups: tuple[EliminatedGroups, ...]

    @property
    def num_core(self) -> int:
        return len(self.core_nodes)


@dataclass(frozen=True)
class _Numbering:
    """Where each free node went. Arrays indexed by free id have num_free + 1 entries, so that a
    fixed endpoint (-1) reads the last one (-1; size 0).

    `core_of` core index (-1: eliminated); `group_of`, `slot_of` its group among those of its size
    and its place in it; `size_of` that size m; `members[m]` (G, m) the groups' nodes;
    `neighbours[m]` (G, 2) their core neighbours (-1 = none); `num_core` the core's size.
    """

    core_of: np.ndarray
    group_of: np.ndarray
    slot_of: np.ndarray
    size_of: np.ndarray
    members: dict[int, np.ndarray]
    neighbours: dict[int, np.ndarray]
    num_core: int


def plan_elimination(free_a: np.ndarray, free_b: np.ndarray, num_free: int, eliminate: bool = True) -> EliminationPlan:
    """Plan for edges with endpoints `free_a`, `free_b` in the free numbering (-1 = fixed node)."""
    both = (free_a >= 0) & (free_b >= 0)
    keys = np.unique(np.minimum(free_a, free_b)[both].astype(np.int64) * num_free + np.maximum(free_a, free_b)[both])
    lo, hi = keys // num_free, keys % num_free
    eliminated, label, size = _eliminated(lo, hi, num_free, eliminate)
    numbering = _number(lo, hi, eliminated, label, size)
    nc = numbering.num_core
    block_keys = _core_pattern(free_a, free_b, numbering)
    core_indices = (block_keys % max(nc, 1)).astype(np.int32)
    core_indptr = np.r_[0, np.cumsum(np.bincount(block_keys // max(nc, 1), minlength=nc))].astype(np.int32)
    groups = (_group(m, free_a, free_b, numbering, block_keys) for m in (1, 2))
    return EliminationPlan(
        np.flatnonzero(~eliminated),
        core_indptr,
        core_indices,
        _core_edge_scatter(free_a, free_b, numbering, block_keys),
        _core_block(block_keys, nc, np.arange(nc), np.arange(nc)),
        tuple(g for g in groups if len(g)),
    )


def _eliminated(
    lo: np.ndarray, hi: np.ndarray, num_free: int, eliminate: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mask of the nodes in groups of one or two nodes of at most two free neighbours each, with the
    component label of every node and the eliminated nodes' count per component."""
    degree = np.bincount(lo, minlength=num_free) + np.bincount(hi, minlength=num_free)
    eliminated = (degree <= 2) if eliminate else np.zeros(num_free, dtype=bool)
    inner = eliminated[lo] & eliminated[hi]
    graph = sp.coo_matrix((np.ones(int(inner.sum())), (lo[inner], hi[inner])), shape=(num_free, num_free))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label[eliminated], minlength=label.max(initial=0) + 1)
    eliminated &= size[label] <= 2
    return eliminated, label, size


def _number(lo: np.ndarray, hi: np.ndarray, eliminated: np.ndarray, label: np.ndarray, size: np.ndarray) -> _Numbering:
    """Core numbering, and groups: eliminated nodes sorted by component; m = component size."""
    num_free = len(eliminated)
    core_nodes = np.flatnonzero(~eliminated)
    core_of = np.full(num_free + 1, -1)  # index num_free (= -1) stays -1 for fixed endpoints
    core_of[core_nodes] = np.arange(len(core_nodes))
    group_of = np.full(num_free + 1, -1)
    slot_of = np.full(num_free + 1, -1)
    size_of = np.zeros(num_free + 1, dtype=np.int64)
    members = {}
    elim_ids = np.flatnonzero(eliminated)
    elim_ids = elim_ids[np.argsort(label[elim_ids], kind="stable")]
    for m in (1, 2):
        ids = elim_ids[size[label[elim_ids]] == m].reshape(-1, m)
        members[m] = ids
        group_of[ids] = np.arange(len(ids))[:, None]
        slot_of[ids] = np.arange(m)[None, :]
        size_of[ids] = m
    neighbours = {m: _core_neighbours(members[m], group_of, core_of, eliminated, lo, hi) for m in (1, 2)}
    return _Numbering(core_of, group_of, slot_of, size_of, members, neighbours, len(core_nodes))


def _core_neighbours(
    ids: np.ndarray, group_of: np.ndarray, core_of: np.ndarray, eliminated: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """(G, 2) distinct core neighbours of each group `ids` (G, m), from the distinct free node pairs."""
    num_core = max(int(np.count_nonzero(~eliminated)), 1)
    neighbours = np.full((len(ids), CORE_SLOTS), -1)
    in_group = np.zeros(len(eliminated), dtype=bool)
    in_group[ids.reshape(-1)] = True
    pair_group, pair_core = [], []
    for u, v in ((lo, hi), (hi, lo)):
        hit = in_group[u] & ~eliminated[v]
        pair_group.append(group_of[u[hit]])
        pair_core.append(core_of[v[hit]])
    gk = np.unique(np.concatenate(pair_group) * num_core + np.concatenate(pair_core))
    g, c = gk // num_core, gk % num_core
    rank = np.arange(len(g)) - np.searchsorted(g, g)
    neighbours[g, rank] = c
    return neighbours


def _core_pattern(free_a: np.ndarray, free_b: np.ndarray, numbering: _Numbering) -> np.ndarray:
    """Sorted keys row·C + col of the core's blocks: diagonal, core-core edges, and the fill of each
    group's two core neighbours."""
    nc, core_of = numbering.num_core, numbering.core_of
    ca, cb = core_of[free_a], core_of[free_b]
    core_edge = (ca >= 0) & (cb >= 0)
    pattern = [np.arange(nc, dtype=np.int64) * (nc + 1)]
    pattern += [
        ca[core_edge].astype(np.int64) * nc + cb[core_edge],
        cb[core_edge].astype(np.int64) * nc + ca[core_edge],
    ]
    for m in (1, 2):
        c1, c2 = numbering.neighbours[m][:, 0], numbering.neighbours[m][:, 1]
        pair = (c1 >= 0) & (c2 >= 0)
        pattern += [c1[pair].astype(np.int64) * nc + c2[pair], c2[pair].astype(np.int64) * nc + c1[pair]]
    return np.unique(np.concatenate(pattern))


def _core_block(block_keys: np.ndarray, nc: int, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Block index of the core blocks (row, col)."""
    return np.searchsorted(block_keys, row.astype(np.int64) * nc + col)


def _core_edge_scatter(
    free_a: np.ndarray, free_b: np.ndarray, numbering: _Numbering, block_keys: np.ndarray
) -> sp.csr_matrix:
    """(core blocks, E): the signed per-edge blocks whose both endpoints are core nodes, into the core."""
    endpoints, core_of = (free_a, free_b), numbering.core_of
    core_rows, core_cols, core_vals = [], [], []
    for r_end, c_end, sign in _EDGE_TERMS:
        rows, cols = core_of[endpoints[r_end]], core_of[endpoints[c_end]]
        hit = (rows >= 0) & (cols >= 0)  # core-core terms, including a group edge's own core diagonal
        core_rows.append(_core_block(block_keys, numbering.num_core, rows[hit], cols[hit]))
        core_cols.append(np.flatnonzero(hit))
        core_vals.append(np.full(int(hit.sum()), sign))
    return _scatter(core_rows, core_cols, core_vals, (len(block_keys), len(free_a)))


def _group(
    m: int, free_a: np.ndarray, free_b: np.ndarray, numbering: _Numbering, block_keys: np.ndarray
) -> EliminatedGroups:
    """The groups of size m: their rows [H_PP, H_PC] from the edges they own, and their Schur blocks' places."""
    slots = m + CORE_SLOTS
    owned = np.maximum(numbering.size_of[free_a], numbering.size_of[free_b]) == m
    group = np.maximum(numbering.group_of[free_a], numbering.group_of[free_b])[owned]
    neighbours = numbering.neighbours[m]
    local_slot = []
    for end in (free_a, free_b):
        node = end[owned]
        slot = np.where(numbering.group_of[node] >= 0, numbering.slot_of[node], -1)
        core_node = numbering.core_of[node]
        for k in range(CORE_SLOTS):
            slot = np.where((core_node >= 0) & (neighbours[group, k] == core_node), m + k, slot)
        local_slot.append(slot)
    rows_t, cols_t, vals_t = [], [], []
    for r_end, c_end, sign in _EDGE_TERMS:
        sr, sc = local_slot[r_end], local_slot[c_end]
        hit = (sr >= 0) & (sr < m) & (sc >= 0)  # rows of the group's own nodes: [H_PP, H_PC]
        rows_t.append((group[hit] * m + sr[hit]) * slots + sc[hit])
        cols_t.append(np.flatnonzero(owned)[hit])
        vals_t.append(np.full(int(hit.sum()), sign))
    members = numbering.members[m]
    edge_scatter = _scatter(rows_t, cols_t, vals_t, (len(members) * m * slots, len(free_a)))
    return EliminatedGroups(m, members, neighbours, edge_scatter, _schur_to_core(neighbours, numbering, block_keys))


def _schur_to_core(neighbours: np.ndarray, numbering: _Numbering, block_keys: np.ndarray) -> sp.csr_matrix:
    """(core blocks, G·4): where each group's 2x2-slot Schur complement adds into the core."""
    rows_s, cols_s = [], []
    for s in range(CORE_SLOTS):
        for t in range(CORE_SLOTS):
            valid = (neighbours[:, s] >= 0) & (neighbours[:, t] >= 0)
            rows_s.append(_core_block(block_keys, numbering.num_core, neighbours[valid, s], neighbours[valid, t]))
            cols_s.append(np.flatnonzero(valid) * CORE_SLOTS * CORE_SLOTS + s * CORE_SLOTS + t)
    vals_s = [np.ones(len(r)) for r in rows_s]
    return _scatter(rows_s, cols_s, vals_s, (len(block_keys), len(neighbours) * CORE_SLOTS * CORE_SLOTS))


def _scatter(rows: list, cols: list, vals: list, shape: tuple[int, int]) -> sp.csr_matrix:
    """Sparse ±1 matrix summing columns into rows (duplicates add)."""
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape)
