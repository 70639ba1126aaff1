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


def plan_elimination(free_a: np.ndarray, free_b: np.ndarray, num_free: int, eliminate: bool = True) -> EliminationPlan:
    """Plan for edges with endpoints `free_a`, `free_b` in the free numbering (-1 = fixed node)."""
    num_edges = len(free_a)
    both = (free_a >= 0) & (free_b >= 0)
    keys = np.unique(np.minimum(free_a, free_b)[both].astype(np.int64) * num_free + np.maximum(free_a, free_b)[both])
    lo, hi = keys // num_free, keys % num_free
    degree = np.bincount(lo, minlength=num_free) + np.bincount(hi, minlength=num_free)
    eliminated = (degree <= 2) if eliminate else np.zeros(num_free, dtype=bool)
    inner = eliminated[lo] & eliminated[hi]
    graph = sp.coo_matrix((np.ones(int(inner.sum())), (lo[inner], hi[inner])), shape=(num_free, num_free))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label[eliminated], minlength=label.max(initial=0) + 1)
    eliminated &= size[label] <= 2
    core_nodes = np.flatnonzero(~eliminated)
    core_of = np.full(num_free + 1, -1)  # index num_free (= -1) stays -1 for fixed endpoints
    core_of[core_nodes] = np.arange(len(core_nodes))

    # Groups: eliminated nodes sorted by component; m = component size.
    group_of = np.full(num_free + 1, -1)
    slot_of = np.full(num_free + 1, -1)
    members_by_size = {}
    size_of = np.zeros(num_free + 1, dtype=np.int64)
    elim_ids = np.flatnonzero(eliminated)
    elim_ids = elim_ids[np.argsort(label[elim_ids], kind="stable")]
    for m in (1, 2):
        ids = elim_ids[size[label[elim_ids]] == m].reshape(-1, m)
        members_by_size[m] = ids
        group_of[ids] = np.arange(len(ids))[:, None]
        slot_of[ids] = np.arange(m)[None, :]
        size_of[ids] = m

    # Core neighbours of each group (distinct), from the distinct free node pairs.
    neighbours = {m: np.full((len(members_by_size[m]), CORE_SLOTS), -1) for m in (1, 2)}
    for m in (1, 2):
        ids = members_by_size[m]
        in_group = np.zeros(num_free, dtype=bool)
        in_group[ids.reshape(-1)] = True
        pair_group, pair_core = [], []
        for u, v in ((lo, hi), (hi, lo)):
            hit = in_group[u] & ~eliminated[v]
            pair_group.append(group_of[u[hit]])
            pair_core.append(core_of[v[hit]])
        gk = np.unique(np.concatenate(pair_group) * max(len(core_nodes), 1) + np.concatenate(pair_core))
        g, c = gk // max(len(core_nodes), 1), gk % max(len(core_nodes), 1)
        rank = np.arange(len(g)) - np.searchsorted(g, g)
        neighbours[m][g, rank] = c

    # Core block pattern: diagonal, core-core edges, and the fill of each group's two core neighbours.
    nc = len(core_nodes)
    ca, cb = core_of[free_a], core_of[free_b]
    core_edge = (ca >= 0) & (cb >= 0)
    pattern = [np.arange(nc, dtype=np.int64) * (nc + 1)]
    pattern += [
        ca[core_edge].astype(np.int64) * nc + cb[core_edge],
        cb[core_edge].astype(np.int64) * nc + ca[core_edge],
    ]
    for m in (1, 2):
        c1, c2 = neighbours[m][:, 0], neighbours[m][:, 1]
        pair = (c1 >= 0) & (c2 >= 0)
        pattern += [c1[pair].astype(np.int64) * nc + c2[pair], c2[pair].astype(np.int64) * nc + c1[pair]]
    block_keys = np.unique(np.concatenate(pattern))
    core_indices = (block_keys % max(nc, 1)).astype(np.int32)
    core_indptr = np.r_[0, np.cumsum(np.bincount(block_keys // max(nc, 1), minlength=nc))].astype(np.int32)

    def core_block(row: np.ndarray, col: np.ndarray) -> np.ndarray:
        return np.searchsorted(block_keys, row.astype(np.int64) * nc + col)

    # Which edges belong to a group (an eliminated endpoint) and which to the core.
    endpoints = (free_a, free_b)
    owner_group = np.maximum(group_of[free_a], group_of[free_b])
    owner_size = np.maximum(size_of[free_a], size_of[free_b])
    core_rows, core_cols, core_vals = [], [], []
    for r_end, c_end, sign in _EDGE_TERMS:
        rows, cols = core_of[endpoints[r_end]], core_of[endpoints[c_end]]
        hit = (rows >= 0) & (cols >= 0)  # core-core terms, including a group edge's own core diagonal
        core_rows.append(core_block(rows[hit], cols[hit]))
        core_cols.append(np.flatnonzero(hit))
        core_vals.append(np.full(int(hit.sum()), sign))
    core_edge_scatter = _scatter(core_rows, core_cols, core_vals, (len(block_keys), num_edges))

    groups = []
    for m in (1, 2):
        slots = m + CORE_SLOTS
        owned = owner_size == m
        group = owner_group[owned]
        local_slot = []
        for end in endpoints:
            node = end[owned]
            slot = np.where(group_of[node] >= 0, slot_of[node], -1)
            core_node = core_of[node]
            for k in range(CORE_SLOTS):
                slot = np.where((core_node >= 0) & (neighbours[m][group, k] == core_node), m + k, slot)
            local_slot.append(slot)
        rows_t, cols_t, vals_t = [], [], []
        for r_end, c_end, sign in _EDGE_TERMS:
            sr, sc = local_slot[r_end], local_slot[c_end]
            hit = (sr >= 0) & (sr < m) & (sc >= 0)  # rows of the group's own nodes: [H_PP, H_PC]
            rows_t.append((group[hit] * m + sr[hit]) * slots + sc[hit])
            cols_t.append(np.flatnonzero(owned)[hit])
            vals_t.append(np.full(int(hit.sum()), sign))
        edge_scatter = _scatter(rows_t, cols_t, vals_t, (len(members_by_size[m]) * m * slots, num_edges))
        c = neighbours[m]
        rows_s, cols_s = [], []
        for s in range(CORE_SLOTS):
            for t in range(CORE_SLOTS):
                valid = (c[:, s] >= 0) & (c[:, t] >= 0)
                rows_s.append(core_block(c[valid, s], c[valid, t]))
                cols_s.append(np.flatnonzero(valid) * CORE_SLOTS * CORE_SLOTS + s * CORE_SLOTS + t)
        vals_s = [np.ones(len(r)) for r in rows_s]
        schur_to_core = _scatter(rows_s, cols_s, vals_s, (len(block_keys), len(c) * CORE_SLOTS * CORE_SLOTS))
        groups.append(EliminatedGroups(m, members_by_size[m], c, edge_scatter, schur_to_core))

    return EliminationPlan(
        core_nodes,
        core_indptr,
        core_indices,
        core_edge_scatter,
        core_block(np.arange(nc), np.arange(nc)),
        tuple(g for g in groups if len(g)),
    )


def _scatter(rows: list, cols: list, vals: list, shape: tuple[int, int]) -> sp.csr_matrix:
    """Sparse ±1 matrix summing columns into rows (duplicates add)."""
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape)
