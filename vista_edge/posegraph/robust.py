"""Robust kernels for loop edges: ρ(s) of the squared weighted residual s = Σ wᵢ rᵢ².

A kernel down-weights an edge whose residual is large (an outlier loop that passed the confidence
test) instead of letting it bend the trajectory. Solved by iteratively reweighted least squares:
the normal equations of an edge are scaled by ρ'(s), as GTSAM's `noiseModel::Robust` does.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from vista_edge.errors import ConfigError
from vista_edge.posegraph.factors import EdgeKind, EdgeSet


class KernelKind(StrEnum):
    NONE = "none"
    HUBER = "huber"
    CAUCHY = "cauchy"


@dataclass(frozen=True)
class RobustKernel:
    """ρ(s) with threshold `k` on the weighted residual norm √s (s = k² is where it bends).

    huber:  ρ = s for s ≤ k², else 2k√s - k²    cauchy: ρ = k² log(1 + s/k²)
    """

    kind: KernelKind = KernelKind.NONE
    k: float = 1.0
    # which edges it acts on: "loop" (loop-closure edges) or "pose" (every pose edge, neighbour and
    # loop, as GTSAM's noiseModel.Robust on each BetweenFactor of a pass); never scale or odometry edges
    edges: str = "loop"

    def __post_init__(self) -> None:
        if self.edges not in ("loop", "pose"):
            raise ConfigError(f"robust kernel edges={self.edges!r}: use 'loop' or 'pose'")
        try:
            object.__setattr__(self, "kind", KernelKind(self.kind))
        except ValueError:
            raise ConfigError(
                f"unknown robust kernel {self.kind!r}: use one of {', '.join(k.value for k in KernelKind)}"
            ) from None
        if not (np.isfinite(self.k) and self.k > 0):
            raise ConfigError(f"robust kernel threshold k={self.k} must be a finite positive number")

    def rho(self, s: np.ndarray) -> np.ndarray:
        """Robust cost of squared weighted residuals `s` (≥ 0)."""
        k2 = self.k * self.k
        if self.kind is KernelKind.HUBER:
            return np.where(s <= k2, s, 2.0 * self.k * np.sqrt(s) - k2)
        if self.kind is KernelKind.CAUCHY:
            return k2 * np.log1p(s / k2)
        return s

    def weight(self, s: np.ndarray) -> np.ndarray:
        """ρ'(s), the IRLS scale of an edge's normal equations (1 for small residuals)."""
        k2 = self.k * self.k
        if self.kind is KernelKind.HUBER:
            return np.where(s <= k2, 1.0, self.k / np.sqrt(np.maximum(s, k2)))
        if self.kind is KernelKind.CAUCHY:
            return 1.0 / (1.0 + s / k2)
        return np.ones_like(s)


def kernel_mask(kernel: RobustKernel, edges: EdgeSet) -> np.ndarray:
    """The edges a fixed kernel acts on: loop edges, or every pose edge (not trusted scale/odometry ones)."""
    if kernel.edges == "loop":
        return edges.loop
    return edges.kinds != EdgeKind.TRUSTED
