"""Sparse Gauss–Newton normal equations H δ = -g over the free nodes, and their Cholesky solve.

The block pattern (one 7x7 block per free node and per edge between free nodes) is fixed for a
problem, so it is sorted once; each iteration only sums the per-edge blocks into it (`reduceat`).
CHOLMOD (scikit-sparse, optional extra `cholmod`) reuses one symbolic analysis across iterations;
without it SciPy's SuperLU factorises the symmetric matrix with a minimum-degree ordering.
"""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

try:  # optional: supernodal Cholesky, several times faster on large graphs
    from sksparse.cholmod import CholmodError, analyze

    HAVE_CHOLMOD = True
except ImportError:  # pragma: no cover - depends on the installation
    HAVE_CHOLMOD = False

BLOCK = 7

#: From this many unknowns METIS orders better than AMD (3000 views: 2x faster factorisation).
METIS_MIN_UNKNOWNS = 20_000

#: Below this many unknowns CHOLMOD's BLAS runs single-threaded: its threads only spin on small
#: supernodes, and a robot's few cores are busy tracking (measured: solves 2 ms -> 40 ms with threads).
THREADED_FACTOR_MIN_UNKNOWNS = 50_000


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


class SingularSystemError(Exception):
    """The damped normal matrix could not be factorised; the caller raises the damping."""


class NormalEquations:
    """H = Σ_e ±Mₑ on blocks (a,a), (b,b), (a,b), (b,a); g = Σ_e ±gₑ on a and b.

    `free_a`/`free_b` give each edge's endpoints in the free numbering (-1 = fixed node). With
    ∂r/∂δ_a = -∂r/∂δ_b the diagonal blocks get +M and the off-diagonal ones -M.
    """

    def __init__(self, free_a: np.ndarray, free_b: np.ndarray, num_free: int, solver: str) -> None:
        self.num_free = num_free
        self._free_a, self._free_b = free_a, free_b
        edge_ids, rows, cols, signs = [], [], [], []
        for row_of, col_of, sign in (
            (free_a, free_a, 1.0),
            (free_b, free_b, 1.0),
            (free_a, free_b, -1.0),
            (free_b, free_a, -1.0),
        ):
            valid = np.flatnonzero((row_of >= 0) & (col_of >= 0))
            edge_ids.append(valid)
            rows.append(row_of[valid])
            cols.append(col_of[valid])
            signs.append(np.full(len(valid), sign))
        edge_ids_all = np.concatenate(edge_ids)
        keys = np.concatenate(rows).astype(np.int64) * num_free + np.concatenate(cols)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
        block_keys = sorted_keys[starts]
        self._contribution_edge = edge_ids_all[order]
        self._contribution_sign = np.concatenate(signs)[order]
        self._starts = starts
        block_rows = block_keys // num_free
        self._indices = (block_keys % num_free).astype(np.int32)
        self._indptr = np.r_[0, np.cumsum(np.bincount(block_rows, minlength=num_free))].astype(np.int32)
        self._diagonal_blocks = np.flatnonzero(block_rows == self._indices)
        self._solver = solver
        self._symbolic = None
        self._factor = None

    def blocks(self, edge_blocks: np.ndarray) -> np.ndarray:
        """Block data of H (nblocks, 7, 7) from the per-edge Mₑ = J_bᵀ W J_b (E, 7, 7)."""
        contributions = edge_blocks[self._contribution_edge] * self._contribution_sign[:, None, None]
        return np.add.reduceat(contributions, self._starts, axis=0)

    def gradient(self, edge_gradients: np.ndarray) -> np.ndarray:
        """g (num_free·7,) from the per-edge gₑ = J_bᵀ W r (E, 7): +gₑ on b, -gₑ on a."""
        n = self.num_free * BLOCK
        g = np.zeros(n)
        lanes = np.arange(BLOCK)
        for index, sign in ((self._free_b, 1.0), (self._free_a, -1.0)):
            valid = index >= 0
            flat = (index[valid, None] * BLOCK + lanes).reshape(-1)
            g += sign * np.bincount(flat, weights=edge_gradients[valid].reshape(-1), minlength=n)
        return g

    def diagonal(self, blocks: np.ndarray) -> np.ndarray:
        """diag(H) in free-node order (num_free·7,)."""
        diag_blocks = np.zeros((self.num_free, BLOCK, BLOCK))
        diag_blocks[self._indices[self._diagonal_blocks]] = blocks[self._diagonal_blocks]
        return np.diagonal(diag_blocks, axis1=1, axis2=2).reshape(-1)

    def factorize(self, blocks: np.ndarray, damping: np.ndarray) -> None:
        """Factorise H + diag(damping); raises SingularSystemError when not positive definite."""
        damped = blocks.copy()
        diag_rows = self._indices[self._diagonal_blocks]
        idx = np.arange(BLOCK)
        damped[self._diagonal_blocks[:, None], idx, idx] += damping.reshape(-1, BLOCK)[diag_rows]
        n = self.num_free * BLOCK
        H = sp.bsr_matrix((damped, self._indices, self._indptr), shape=(n, n)).tocsc()
        self._factor = None
        if self._solver == "cholmod":
            _blas_threads(2 if n >= THREADED_FACTOR_MIN_UNKNOWNS else 1)
            try:
                if self._symbolic is None:
                    self._symbolic = _analyze(H)
                self._factor = self._symbolic.cholesky(H).solve_A
            except CholmodError as error:
                raise SingularSystemError(str(error)) from error
            finally:
                _blas_threads(1)
        else:
            try:
                lu = spla.splu(H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
            except RuntimeError as error:
                raise SingularSystemError(str(error)) from error
            self._factor = lu.solve

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """x with (H + diag(damping)) x = rhs for the last factorised matrix (possibly of an earlier iterate)."""
        x = self._factor(rhs)
        if not np.all(np.isfinite(x)):
            raise SingularSystemError("non-finite step")
        return x


def _analyze(H: sp.csc_matrix):
    """CHOLMOD symbolic analysis: METIS for large systems (AMD where CHOLMOD was built without it)."""
    if H.shape[0] > METIS_MIN_UNKNOWNS:
        try:
            return analyze(H, ordering_method="metis")
        except CholmodError:
            pass
    return analyze(H, ordering_method="amd")


def resolve_solver(name: str) -> str:
    """'auto' -> 'cholmod' when scikit-sparse is installed, else 'splu'."""
    if name == "auto":
        return "cholmod" if HAVE_CHOLMOD else "splu"
    return name
