"""Sparse Gauss–Newton normal equations H δ = -g over the free nodes, and their solve.

The pass nodes (two edges each) are eliminated exactly by their Schur complement before
factorising (see `elimination`): at 3000 views only the ~15 % "core" unknowns reach the sparse
Cholesky. All index maps are built once per problem; each iteration sums the per-edge 7x7
blocks with sparse ±1 scatter matrices, condenses the small dense groups in one batch, and
gathers the core blocks straight into CSC storage. The core is factorised by

- "cholmod": CHOLMOD (scikit-sparse, optional extra `cholmod`), its block rows already in a
  fill-reducing order of the node graph, one symbolic analysis reused across iterations;
- "frontal": `frontal.FrontalCholesky`, nested dissection of the node graph and dense fronts on
  NumPy/SciPy's own BLAS (every install; the default without CHOLMOD for large cores);
- "splu": SciPy's SuperLU with a minimum-degree ordering (small cores, where it is quickest).

Large systems use several cores for the per-edge work (see `rows`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vista_edge.posegraph import frontal
from vista_edge.posegraph.elimination import BLOCK, CORE_SLOTS, EliminationPlan, plan_elimination
from vista_edge.posegraph.rows import WORKERS, map_rows

try:  # optional: supernodal Cholesky, several times faster on large graphs
    from sksparse.cholmod import CholmodError, analyze

    HAVE_CHOLMOD = True
except ImportError:  # pragma: no cover - depends on the installation
    HAVE_CHOLMOD = False

#: From this many core unknowns METIS orders better than AMD (1000 views: 12 % less fill).
METIS_MIN_UNKNOWNS = 5_000

#: Below this many unknowns CHOLMOD's BLAS runs single-threaded: its threads only spin on small
#: supernodes (measured: 2 ms solves became 40 ms with threads), and a robot's cores are busy
#: tracking. Above it the supernodes are big enough to share (3000 views, 2 cores: factorisation
#: 0.85 s -> 0.53 s, solve 20 ms -> 14 ms).
THREADED_FACTOR_MIN_UNKNOWNS = 5_000

#: Without CHOLMOD, cores of at least this many unknowns get the frontal Cholesky, smaller ones
#: SuperLU (whose minimum-degree order fills a loop-heavy core almost densely: 3000 views with 35 %
#: loop passes took over 300 s with SuperLU).
FRONTAL_MIN_UNKNOWNS = 5_000

SOLVERS = ("auto", "cholmod", "frontal", "splu")


def _openblas_thread_setter():
    """openblas_set_num_threads of the system OpenBLAS CHOLMOD links to, or None."""
    name = ctypes.util.find_library("openblas")
    try:
        return ctypes.CDLL(name or "libopenblas.so.0").openblas_set_num_threads
    except (OSError, AttributeError):
        return None


_SET_BLAS_THREADS = _openblas_thread_setter() if HAVE_CHOLMOD else None


def _blas_threads(count: int) -> None:
    if _SET_BLAS_THREADS is not None:
        _SET_BLAS_THREADS(count)


@contextmanager
def _blas_threads_for(unknowns: int) -> Iterator[None]:
    """CHOLMOD's BLAS on WORKERS threads while a large system is factorised or solved, else on one."""
    _blas_threads(WORKERS if unknowns >= THREADED_FACTOR_MIN_UNKNOWNS else 1)
    try:
        yield
    finally:
        _blas_threads(1)


class SingularSystemError(Exception):
    """The damped normal matrix could not be factorised; the caller raises the damping."""


@dataclass(frozen=True)
class Assembled:
    """Undamped H at one iterate: the groups' rows [H_PP, H_PC], the core blocks and diag(H)."""

    elements: tuple[np.ndarray, ...]  # per group its rows [H_PP, H_PC] (G, 7m, 7(m+2))
    core_blocks: np.ndarray  # (core blocks, 7, 7) without the groups' Schur complements
    diagonal: np.ndarray  # (num_free·7,)


@dataclass(frozen=True)
class _Condensed:
    """A factorised group: H_PP⁻¹ (G, 7m, 7m) and the coupling H_PC (G, 7m, 14)."""

    inverse: np.ndarray
    coupling: np.ndarray


class NormalEquations:
    """H = Σ_e ±Mₑ on blocks (a,a), (b,b), (a,b), (b,a); g = Σ_e ±gₑ on a and b.

    `free_a`/`free_b` give each edge's endpoints in the free numbering (-1 = fixed node). With
    ∂r/∂δ_a = -∂r/∂δ_b the diagonal blocks get +M and the off-diagonal ones -M.
    """

    def __init__(
        self, free_a: np.ndarray, free_b: np.ndarray, num_free: int, solver: str, eliminate: bool = True
    ) -> None:
        self.num_free = num_free
        self._free_a, self._free_b = free_a, free_b
        self._plan = plan_elimination(free_a, free_b, num_free, eliminate)
        nc = self._plan.num_core
        n = nc * BLOCK
        if solver == "auto":
            solver = "cholmod" if HAVE_CHOLMOD else "frontal" if n >= FRONTAL_MIN_UNKNOWNS else "splu"
        self.solver = solver
        # Core block pattern, its block rows/columns renumbered in a fill-reducing order when
        # CHOLMOD factorises (`_order`: the scalar unknown at each position of that order).
        indptr, indices = self._plan.core_indptr, self._plan.core_indices
        rows = np.repeat(np.arange(nc), np.diff(indptr))
        block_ids = np.arange(len(indices))
        self._order = None
        self._frontal = None
        if solver in ("cholmod", "frontal") and nc > 1:
            if solver == "cholmod":
                order = _block_ordering(self._plan)
            else:
                order, self._frontal = frontal.analyze(self._plan.core_indptr, self._plan.core_indices, BLOCK)
            rank = np.empty(nc, dtype=np.int64)
            rank[order] = np.arange(nc)
            rows, cols = rank[rows], rank[indices]
            block_ids = np.lexsort((cols, rows))
            rows, indices = rows[block_ids], cols[block_ids].astype(np.int32)
            indptr = np.r_[0, np.cumsum(np.bincount(rows, minlength=nc))].astype(np.int32)
            self._order = (order[:, None] * BLOCK + np.arange(BLOCK)).reshape(-1)
        # CSC storage of the core matrix and where each entry sits in the flat block data.
        position = sp.bsr_matrix(
            (
                (
                    block_ids[:, None, None] * BLOCK * BLOCK + np.arange(1, BLOCK * BLOCK + 1).reshape(BLOCK, BLOCK)
                ).astype(float),
                indices,
                indptr,
            ),
            shape=(n, n),
        ).tocsc()
        position.sort_indices()
        self._csc_gather = position.data.astype(np.int64) - 1
        self._csc_indices, self._csc_indptr = position.indices, position.indptr
        self._symbolic = None
        self._factor = None
        self._condensed: list[_Condensed] = []

    @property
    def num_core(self) -> int:
        """Unknown nodes left for the sparse factorisation after elimination."""
        return self._plan.num_core

    def blocks(self, edge_blocks: np.ndarray) -> Assembled:
        """H from the per-edge Mₑ = J_bᵀ W J_b (E, 7, 7)."""
        flat = edge_blocks.reshape(len(edge_blocks), BLOCK * BLOCK)
        elements = []
        for group in self._plan.groups:
            slots = group.m + CORE_SLOTS
            K = (group.edge_scatter @ flat).reshape(len(group), group.m, slots, BLOCK, BLOCK)
            elements.append(K.transpose(0, 1, 3, 2, 4).reshape(len(group), group.m * BLOCK, slots * BLOCK))
        core = (self._plan.core_edge_scatter @ flat).reshape(-1, BLOCK, BLOCK)
        lanes = np.arange(BLOCK)
        edge_diagonal = edge_blocks[:, lanes, lanes]
        return Assembled(tuple(elements), core, self._scatter_nodes(edge_diagonal, edge_diagonal))

    def _scatter_nodes(self, on_a: np.ndarray, on_b: np.ndarray) -> np.ndarray:
        """Σ over edges of per-edge 7-vectors onto their free endpoints (num_free·7,)."""
        n = self.num_free * BLOCK
        out = np.zeros(n)
        lanes = np.arange(BLOCK)
        for index, values in ((self._free_a, on_a), (self._free_b, on_b)):
            valid = index >= 0
            flat = (index[valid, None] * BLOCK + lanes).reshape(-1)
            out += np.bincount(flat, weights=values[valid].reshape(-1), minlength=n)
        return out

    def gradient(self, edge_gradients: np.ndarray) -> np.ndarray:
        """g (num_free·7,) from the per-edge gₑ = J_bᵀ W r (E, 7): +gₑ on b, -gₑ on a."""
        return self._scatter_nodes(-edge_gradients, edge_gradients)

    def diagonal(self, assembled: Assembled) -> np.ndarray:
        """diag(H) in free-node order (num_free·7,)."""
        return assembled.diagonal

    def factorize(self, assembled: Assembled, damping: np.ndarray) -> None:
        """Factorise H + diag(damping); raises SingularSystemError when not positive definite."""
        plan = self._plan
        damping = damping.reshape(-1, BLOCK)
        lanes = np.arange(BLOCK)
        core = assembled.core_blocks.copy()
        core[plan.core_diagonal_blocks[:, None], lanes, lanes] += damping[plan.core_nodes]
        core = core.reshape(len(core), BLOCK * BLOCK)
        self._condensed, self._factor = [], None  # nothing stale survives a failed factorisation
        for group, K in zip(plan.groups, assembled.elements, strict=True):
            local_damping = damping[group.nodes].reshape(len(group), group.m * BLOCK)
            inverse, coupling, schur = map_rows(partial(_condense, K, local_damping), len(group))
            core += group.schur_to_core @ schur
            self._condensed.append(_Condensed(inverse, coupling))
        n = plan.num_core * BLOCK
        if n == 0:
            self._factor = lambda rhs: rhs
            return
        H = sp.csc_matrix((core.reshape(-1)[self._csc_gather], self._csc_indices, self._csc_indptr), shape=(n, n))
        if self.solver == "frontal" and self._frontal is not None:
            try:  # H is symmetric: its CSC arrays are also its CSR arrays
                self._frontal.factorize(sp.csr_matrix((H.data, H.indices, H.indptr), shape=(n, n)))
            except frontal.NotPositiveDefiniteError as error:
                raise SingularSystemError(str(error)) from error
            self._factor = self._frontal.solve
        elif self.solver == "cholmod":
            try:
                with _blas_threads_for(n):
                    if self._symbolic is None:
                        self._symbolic = analyze(H, ordering_method="natural")  # rows already in fill-reducing order
                    self._factor = self._symbolic.cholesky(H).solve_A
            except CholmodError as error:
                raise SingularSystemError(str(error)) from error
        else:
            try:
                lu = spla.splu(H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
            except RuntimeError as error:
                raise SingularSystemError(str(error)) from error
            self._factor = lu.solve

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """x with (H + diag(damping)) x = rhs for the last factorised matrix (possibly of an earlier iterate)."""
        plan = self._plan
        b = rhs.reshape(-1, BLOCK)
        core_rhs = b[plan.core_nodes].reshape(-1).copy()
        local_rhs = []
        for group, condensed in zip(plan.groups, self._condensed, strict=True):
            b_local = b[group.nodes].reshape(len(group), -1)
            local_rhs.append(b_local)
            pushed = map_rows(partial(_pushed_to_core, condensed, b_local), len(group)).reshape(-1, BLOCK)
            core_ids = group.core.reshape(-1)
            valid = core_ids >= 0
            flat = (core_ids[valid, None] * BLOCK + np.arange(BLOCK)).reshape(-1)
            core_rhs -= np.bincount(flat, weights=pushed[valid].reshape(-1), minlength=len(core_rhs))
        with _blas_threads_for(len(core_rhs)):
            if self._order is None:
                x_core = self._factor(core_rhs)
            else:
                x_core = np.empty_like(core_rhs)
                x_core[self._order] = self._factor(core_rhs[self._order])
        if not np.all(np.isfinite(x_core)):
            raise SingularSystemError("non-finite step")
        x = np.empty_like(b)
        x[plan.core_nodes] = x_core.reshape(-1, BLOCK)
        padded = np.vstack([x_core.reshape(-1, BLOCK), np.zeros((1, BLOCK))])  # index -1 = no neighbour
        for group, condensed, b_local in zip(plan.groups, self._condensed, local_rhs, strict=True):
            neighbours = padded[group.core].reshape(len(group), -1)
            x_local = map_rows(partial(_back_substituted, condensed, b_local, neighbours), len(group))
            x[group.nodes] = x_local.reshape(len(group), group.m, BLOCK)
        return x.reshape(-1)


def _pushed_to_core(condensed: _Condensed, b_local: np.ndarray, rows: slice) -> np.ndarray:
    """H_CP H_PP⁻¹ b_P of the groups in `rows`: what eliminating them moves onto the core's rhs."""
    y = _matvec(condensed.inverse[rows], b_local[rows])
    return _matvec(np.swapaxes(condensed.coupling[rows], 1, 2), y)


def _back_substituted(condensed: _Condensed, b_local: np.ndarray, neighbours: np.ndarray, rows: slice) -> np.ndarray:
    """x_P = H_PP⁻¹ (b_P - H_PC x_C) of the groups in `rows`, from their core neighbours' x_C."""
    return _matvec(condensed.inverse[rows], b_local[rows] - _matvec(condensed.coupling[rows], neighbours[rows]))


def _condense(K: np.ndarray, damping: np.ndarray, rows: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the groups in `rows` of K = [H_PP, H_PC] (G, p, p + 14) and their damping (G, p): H_PP⁻¹
    (damped), H_PC and the Schur terms -H_CP H_PP⁻¹ H_PC in core-block layout (4 per group, 49)."""
    K, damping = K[rows], damping[rows]
    p = damping.shape[1]
    A = K[:, :, :p] + _batched_diag(damping)
    try:
        np.linalg.cholesky(A)  # positive definiteness check (H_PP⁻¹ below)
    except np.linalg.LinAlgError as error:
        raise SingularSystemError(str(error)) from error
    inverse = np.linalg.inv(A)
    coupling = np.ascontiguousarray(K[:, :, p:])
    schur = -(np.swapaxes(coupling, 1, 2) @ (inverse @ coupling))
    schur = schur.reshape(len(K), CORE_SLOTS, BLOCK, CORE_SLOTS, BLOCK).transpose(0, 1, 3, 2, 4)
    return inverse, coupling, schur.reshape(-1, BLOCK * BLOCK)


def _batched_diag(values: np.ndarray) -> np.ndarray:
    """(G, k) -> (G, k, k) diagonal matrices."""
    out = np.zeros((*values.shape, values.shape[-1]))
    lanes = np.arange(values.shape[-1])
    out[:, lanes, lanes] = values
    return out


def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched M v: (G, i, j) x (G, j) -> (G, i)."""
    return (M @ v[..., None])[..., 0]


def _block_ordering(plan: EliminationPlan) -> np.ndarray:
    """Fill-reducing order of the core's 7x7 block rows, from CHOLMOD on the block pattern.

    Ordering the node graph instead of the 7x larger scalar one is 3-4x faster and, at 3000
    views, gives METIS 3 % less fill (every node's 7 unknowns stay together in a supernode).
    METIS for large systems (AMD where CHOLMOD was built without it, and below METIS_MIN_UNKNOWNS).
    """
    nc = plan.num_core
    pattern = (
        sp.csc_matrix((np.ones(len(plan.core_indices)), plan.core_indices, plan.core_indptr), shape=(nc, nc))
        + sp.identity(nc, format="csc") * nc
    )  # values only need to make the pattern "positive definite"
    if nc * BLOCK > METIS_MIN_UNKNOWNS:
        try:
            return analyze(pattern, ordering_method="metis").P()
        except CholmodError:
            pass
    return analyze(pattern, ordering_method="amd").P()


def resolve_solver(name: str) -> str:
    """'auto' -> 'cholmod' when scikit-sparse is installed, else 'auto' (frontal or splu by core size)."""
    if name == "auto":
        return "cholmod" if HAVE_CHOLMOD else "auto"
    return name
