"""Levenberg–Marquardt on the Sim(3) pose graph (GTSAM `LevenbergMarquardtOptimizer` structure).

Cost F = Σₑ ρₑ(sₑ), sₑ = rₑᵀΩₑrₑ (Ω = diag(w) unless an edge has a full information matrix; ρ =
identity except on loop edges with a fixed robust kernel; data-driven outlier weights are `irls`).
Each iteration linearises, solves (H + λ·D) δ = -g with D = clip(diag H) (Marquardt scaling),
updates the free nodes N ← Exp(δ)·N, and accepts the step only if the WEIGHTED cost decreased
(the official code judges steps on the unweighted loss). λ follows Nielsen's rule on the gain
ratio actual/predicted decrease, but falls up to 10x per good step: the long-chain soft modes of
a pose graph have eigenvalues far below diag(H), and slow damping decay makes LM linear there.
Factorisations are reused for chord steps while they pay (see `levenberg_marquardt`).
The result is never costlier than the input.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum
from functools import partial

import numpy as np

from vista_edge.errors import ConfigError
from vista_edge.geometry import sim3
from vista_edge.posegraph import factors
from vista_edge.posegraph.normal_equations import (
    HAVE_CHOLMOD,
    SOLVERS,
    NormalEquations,
    SingularSystemError,
    resolve_solver,
)
from vista_edge.posegraph.outliers import OutlierModel
from vista_edge.posegraph.robust import RobustKernel, kernel_mask
from vista_edge.posegraph.rows import map_rows


class StopReason(StrEnum):
    CONVERGED_COST = "relative cost decrease below rel_cost_tol"
    CONVERGED_STEP = "step below step_tol"
    CONVERGED_GRADIENT = "gradient below grad_tol"
    MAX_ITERATIONS = "max_iters reached"
    NO_DECREASE = "no damping gave a lower cost"
    NOTHING_TO_DO = "no free node or no edge"


@dataclass(frozen=True)
class LMParams:
    """Levenberg–Marquardt settings; every default is what `PoseGraph.optimize` uses."""

    max_iters: int = 50  # iteration cap (accepted or not)
    # Stop when (F_old - F_new)/F_new, or during chord steps the decrease still to come at their
    # measured linear rate (relative to F_new), falls below this: GTSAM's default. Near the
    # optimum LM gains digits fast, so 1e-5 already lands within ~1e-6 of the optimal cost; pass
    # 1e-9 or less to converge to the last digits (the tests do).
    rel_cost_tol: float = 1e-5
    step_tol: float = 1e-12  # stop when max |δ| falls below this (rad / log-scale / world units)
    grad_tol: float = 1e-14  # stop when max |g| / max(F, 1) falls below this
    lambda_init: float = 1e-5  # initial damping, relative to diag(H)
    lambda_down_max: float = 0.1  # strongest damping decrease after a good step (Nielsen uses 1/3)
    lambda_min: float = 1e-15
    lambda_max: float = 1e12  # give up (NO_DECREASE) beyond this
    chord_max_step: float = 0.5  # chord steps only after a fresh step with max |δ| below this
    chord_rate: float = 0.5  # reuse the last factorisation while each step's decrease is < this x the previous one
    diag_min: float = 1e-6  # Marquardt diagonal clamp, as the official [1e-6, 1e32]
    diag_max: float = 1e32
    robust: RobustKernel = field(default_factory=RobustKernel)  # applied to loop edges only
    # data-driven outlier weighting of neighbour and loop passes (`outliers`); None = plain least squares
    outliers: OutlierModel | None = None
    # "auto": cholmod if installed, else frontal on large cores and splu on small ones; or one of
    # "cholmod", "frontal", "splu" (see `normal_equations`)
    linear_solver: str = "auto"

    def __post_init__(self) -> None:
        if not (isinstance(self.max_iters, int) and self.max_iters >= 0):
            raise ConfigError(f"max_iters={self.max_iters!r} must be a non-negative integer")
        for name in ("rel_cost_tol", "step_tol", "grad_tol", "lambda_init", "lambda_min", "lambda_max"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name}={value!r} must be a finite non-negative number")
        if self.linear_solver not in SOLVERS:
            raise ConfigError(f"linear_solver={self.linear_solver!r}: use one of {', '.join(SOLVERS)}")
        if self.linear_solver == "cholmod" and not HAVE_CHOLMOD:
            raise ConfigError("linear_solver='cholmod' needs scikit-sparse: pip install 'vista-edge[cholmod]'")

    @classmethod
    def realtime(cls) -> LMParams:
        """Preset for windowed optimisation while tracking: looser tolerances, at most 10 iterations."""
        return cls(max_iters=10, rel_cost_tol=1e-4, step_tol=1e-8)


@dataclass(frozen=True)
class OptimizeReport:
    """What one optimisation did. Costs are the optimised objective (robust where a kernel is on)."""

    cost_before: float
    cost_after: float
    iterations: int  # linearisations
    rejected_steps: int
    factorizations: int  # Cholesky factorisations (chord steps reuse the last one)
    time_s: float
    stop_reason: StopReason
    num_free_nodes: int
    num_edges: int
    linear_solver: str = ""  # what factorised the core: "cholmod", "frontal" or "splu" ("" = nothing to do)
    # outlier weighting (LMParams.outliers): reweighting rounds run, passes down-weighted (weight < 1)
    # and rejected (weight < OutlierModel.reject_weight) at the end; 0 without it
    robust_rounds: int = 0
    downweighted: int = 0
    rejected: int = 0


class _Iterate:
    """Poses with what every later step needs from them: node inverses, residuals r, sₑ and F."""

    def __init__(self, world_T_nodes: np.ndarray, edges: factors.EdgeSet, kernel: RobustKernel) -> None:
        self.poses = world_T_nodes
        self.inverses = sim3.inverse(world_T_nodes)
        self.r = map_rows(lambda rows: factors.residuals(world_T_nodes, edges.subset(rows), self.inverses), len(edges))
        self.s = factors.edge_costs(self.r, edges)
        self.cost = float(np.sum(np.where(kernel_mask(kernel, edges), kernel.rho(self.s), self.s)))


class _Linearization:
    """Gradient (always) and normal-matrix blocks (only when a factorisation needs them) at one iterate.

    With `with_blocks` the Jacobians are formed at once and give g as Jᵀ(w∘r); otherwise (chord
    steps) g comes from the matrix-free product, and the blocks only if later asked for.
    """

    def __init__(
        self, system: NormalEquations, at: _Iterate, edges: factors.EdgeSet, kernel: RobustKernel, with_blocks: bool
    ) -> None:
        irls = np.where(kernel_mask(kernel, edges), kernel.weight(at.s), 1.0)
        self._system, self._r = system, at.r
        self._weight = irls[:, None] * edges.weight
        self._information = None if edges.information is None else irls[:, None, None] * edges.information
        self._b_inv = at.inverses[edges.b]
        self._blocks = None
        if with_blocks:
            edge_gradients, edge_blocks = map_rows(self._linearize_rows, len(edges))
            self._blocks = system.blocks(edge_blocks)
        else:
            edge_gradients = map_rows(
                lambda rows: factors.gradients_b(at.r[rows], self._weighted(rows), self._b_inv[rows]), len(edges)
            )
        self.g = system.gradient(edge_gradients)

    def _weighted(self, rows: slice) -> np.ndarray:
        """Ω·r of the edges in `rows`."""
        information = None if self._information is None else self._information[rows]
        return factors.weighted(self._r[rows], self._weight[rows], information)

    def _linearize_rows(self, rows: slice) -> tuple[np.ndarray, np.ndarray]:
        """Per-edge gradients J_bᵀ(Ω r) and normal blocks J_bᵀ Ω J_b of the edges in `rows`."""
        jacobian_b = factors.jacobians_b(self._r[rows], self._b_inv[rows])
        edge_gradients = np.einsum("eji,ej->ei", jacobian_b, self._weighted(rows))
        if self._information is None:
            weighted_jacobian = self._weight[rows][:, :, None] * jacobian_b
        else:
            weighted_jacobian = self._information[rows] @ jacobian_b
        return edge_gradients, np.swapaxes(jacobian_b, 1, 2) @ weighted_jacobian

    def blocks(self):
        if self._blocks is None:
            self._blocks = self._system.blocks(map_rows(self._linearize_rows, len(self._r))[1])
        return self._blocks


def _left_update(steps: np.ndarray, world_T_free: np.ndarray, rows: slice) -> np.ndarray:
    """N ← Exp(δ)·N for the free nodes in `rows`."""
    return sim3.exp(steps[rows]) @ world_T_free[rows]


def levenberg_marquardt(
    world_T_nodes: np.ndarray, free: np.ndarray, edges: factors.EdgeSet, params: LMParams
) -> tuple[np.ndarray, OptimizeReport]:
    """Optimise the nodes with `free` True (N,); edges must each touch a free node. Returns (poses, report).

    A factorisation is reused for "chord" steps (gradient at the new iterate, matrix of an older
    one) while each step still removes most of the previous decrease; a rejected chord step or a
    slow one triggers a fresh factorisation. Fixed points are the same (g = 0), so the optimum is exact.
    """
    run = _Run(world_T_nodes, free, edges, params)
    reason = run.optimize()
    return run.poses, run.report(reason)


class _Run:
    """One optimisation's state: the accepted iterate, the damping λ (and its growth ν), the counters.

    `need_factor` says whether the next solve factorises afresh; `last_decrease` and `chord_before`
    are what the chord-step rule compares against.
    """

    def __init__(self, world_T_nodes: np.ndarray, free: np.ndarray, edges: factors.EdgeSet, params: LMParams) -> None:
        self.start = time.perf_counter()
        self.params, self.edges, self.kernel = params, edges, params.robust
        self.poses = world_T_nodes.copy()
        self.free_ids = np.flatnonzero(free)
        self.current = _Iterate(self.poses, edges, self.kernel)
        self.cost = self.cost_before = self.current.cost
        self.iterations = self.rejected = self.factorizations = 0
        self.system: NormalEquations | None = None
        self.lam, self.nu = params.lambda_init, 2.0
        self.need_factor, self.last_decrease, self.scaling, self.chord_before = True, np.inf, None, False

    def report(self, reason: StopReason) -> OptimizeReport:
        return OptimizeReport(
            self.cost_before,
            self.cost,
            self.iterations,
            self.rejected,
            self.factorizations,
            time.perf_counter() - self.start,
            reason,
            len(self.free_ids),
            len(self.edges),
            "" if self.system is None else self.system.solver,
        )

    def optimize(self) -> StopReason:
        """Linearise and step until a convergence test, the damping limit or `max_iters` stops it."""
        if len(self.free_ids) == 0 or len(self.edges) == 0:
            return StopReason.NOTHING_TO_DO
        free_index = np.full(len(self.poses), -1)
        free_index[self.free_ids] = np.arange(len(self.free_ids))
        edges, params = self.edges, self.params
        self.system = NormalEquations(
            free_index[edges.a], free_index[edges.b], len(self.free_ids), resolve_solver(params.linear_solver)
        )
        while self.iterations < params.max_iters:
            self.iterations += 1
            lin = _Linearization(self.system, self.current, edges, self.kernel, with_blocks=self.need_factor)
            if np.max(np.abs(lin.g)) <= params.grad_tol * max(self.cost, 1.0):
                return StopReason.CONVERGED_GRADIENT
            reason = self._step(lin)
            if reason is not None:
                return reason
        return StopReason.MAX_ITERATIONS

    def _step(self, lin: _Linearization) -> StopReason | None:
        """Solve and try steps at one linearisation, raising λ after each rejected fresh step.

        None once a step is accepted; a stop reason when the run ends here.
        """
        while True:
            fresh = self.need_factor
            delta = self._solve(lin)
            if delta is not None:
                if np.max(np.abs(delta)) <= self.params.step_tol:
                    return StopReason.CONVERGED_STEP
                candidate = self.poses.copy()
                update = partial(_left_update, delta.reshape(-1, 7), self.poses[self.free_ids])
                candidate[self.free_ids] = map_rows(update, len(self.free_ids))
                trial = _Iterate(candidate, self.edges, self.kernel)
                if np.isfinite(trial.cost) and trial.cost < self.cost:
                    return self._accept(lin, delta, fresh, trial)
            if fresh:
                self.rejected += 1
                self.lam, self.nu = self.lam * self.nu, self.nu * 2.0
                if self.lam > self.params.lambda_max:
                    return StopReason.NO_DECREASE
            self.need_factor = True

    def _solve(self, lin: _Linearization) -> np.ndarray | None:
        """δ from (H + λD) δ = -g, factorising first when needed; None when the system is singular."""
        if self.need_factor:
            self.scaling = np.clip(self.system.diagonal(lin.blocks()), self.params.diag_min, self.params.diag_max)
            try:
                self.system.factorize(lin.blocks(), self.lam * self.scaling)
                self.factorizations += 1
                self.need_factor = False
            except SingularSystemError:
                pass
        if self.need_factor:
            return None
        try:
            return self.system.solve(-lin.g)
        except SingularSystemError:
            self.need_factor = True
            return None

    def _accept(self, lin: _Linearization, delta: np.ndarray, fresh: bool, trial: _Iterate) -> StopReason | None:
        """Take the step: update λ (fresh steps) or the chord rule, then test the cost decrease."""
        params = self.params
        new_cost = trial.cost
        decrease = self.cost - new_cost
        if fresh:
            # F(δ) ≈ F + 2gᵀδ + δᵀHδ with (H + λD)δ = -g: predicted decrease = -gᵀδ + λδᵀDδ.
            predicted = -float(delta @ lin.g) + self.lam * float(delta @ (self.scaling * delta))
            gain = decrease / max(predicted, 1e-300)
            self.lam = max(self.lam * max(params.lambda_down_max, 1.0 - (2.0 * gain - 1.0) ** 3), params.lambda_min)
            self.nu = 2.0
            # After a large step the old matrix no longer models the cost: refactor.
            self.need_factor = float(np.max(np.abs(delta))) > params.chord_max_step
            remaining = decrease
        else:
            # Chord step with the factor of an earlier iterate: refactor once it stops paying.
            self.need_factor = decrease > params.chord_rate * self.last_decrease
            # Successive chord steps converge linearly at rate q = decrease / last decrease:
            # what is still to gain is about decrease·q/(1-q), what the tolerance is about.
            rate = decrease / self.last_decrease
            remaining = decrease * rate / (1.0 - rate) if self.chord_before and rate < 1.0 else decrease
        self.last_decrease, self.chord_before = decrease, not fresh
        self.poses, self.cost, self.current = trial.poses, new_cost, trial
        if min(decrease, remaining) <= params.rel_cost_tol * new_cost:
            return StopReason.CONVERGED_COST
        return None
