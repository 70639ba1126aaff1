"""Outlier weights with no unit to tune: a robust residual scale from the data, and a χ² threshold.

A confident, wrong pass (symmetric room, repetitive texture, a loop that only looks alike) must
not bend the map. Its residual is in the network's units, which change with the scene, so no
constant threshold fits: the scale of an inlier comes from the residuals themselves. Per edge
class (neighbour passes, loop passes) and per tangent block (rho: translation, phi: rotation,
sigma: log scale), the whitened residual z = √w·r of the inliers has some unknown spread σ_b; the
median of ‖z_b‖² over the class estimates it robustly (it survives up to half the edges being
wrong): σ_b² = median ‖z_b‖² / median(χ²_d). The normalised cost s̃ = Σ_b ‖z_b‖²/σ_b² of an inlier
then follows χ²₇, and an edge above the χ²₇ quantile `quantile` is down-weighted by τ²/s̃: the
robust cost is ρ(s̃) = s̃ up to τ², τ²(1 + ln(s̃/τ²)) beyond (a flat-core Cauchy tail: inliers keep
their exact least-squares weight, so a clean graph gives the plain optimum; a gross outlier's pull
falls as 1/‖r‖). Trusted edges (scale edges, visual odometry) are never down-weighted.

Loop passes are harder pairs than neighbour passes (less overlap, more rotation), so they get
their own scale when there are enough of them to estimate one (`min_class_edges`), never below the
neighbours' (a loop is not more precise than a neighbour pass).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from vista_edge.errors import ConfigError
from vista_edge.posegraph.factors import EdgeKind

#: Tangent blocks of the sim(3) residual (rho, phi, sigma) and the median of χ² with their sizes.
BLOCKS = (slice(0, 3), slice(3, 6), slice(6, 7))
CHI2_MEDIAN = np.array([2.365974, 2.365974, 0.454936])
#: Finest residual spread believed (relative baseline, radian, log scale): far below any network's
#: accuracy, far above float32 rounding.
RESOLUTION = 1e-4


@dataclass(frozen=True)
class OutlierModel:
    """Settings of the data-driven outlier weighting (iteratively reweighted LM); defaults are the pipeline's.

    `quantile`: χ²₇ quantile of the normalised cost where down-weighting starts (0.999: one clean
    edge in a thousand is touched, and only mildly). `reject_weight`: a final weight below this
    counts the edge as rejected (its residual is > 10x the threshold's). `max_rounds`: reweighting
    rounds after the first plain solve. `weight_tol`: stop when no weight moved by more than this.
    `min_weight`: floor, so a node held only by a rejected edge stays determined. `anneal`: the
    first round's threshold is the worst normalised cost / `anneal`, and falls by `anneal` per
    round to τ² (graduated, as GNC: a right pass bent by a wrong one is not cut with it).
    """

    quantile: float = 0.999
    reject_weight: float = 0.1
    max_rounds: int = 8
    weight_tol: float = 0.1
    anneal: float = 16.0
    min_weight: float = 1e-4
    min_class_edges: int = 12

    def __post_init__(self) -> None:
        if not 0.5 < self.quantile < 1.0:
            raise ConfigError(f"outlier quantile={self.quantile!r} must be in (0.5, 1)")
        if not 0.0 < self.min_weight < self.reject_weight < 1.0:
            raise ConfigError("outlier weights need 0 < min_weight < reject_weight < 1")
        if not (isinstance(self.max_rounds, int) and self.max_rounds >= 1):
            raise ConfigError(f"outlier max_rounds={self.max_rounds!r} must be an integer >= 1")

    @property
    def threshold(self) -> float:
        """τ², the χ²₇ `quantile`."""
        return _chi2_quantile(self.quantile, 7)


@functools.cache
def _chi2_quantile(quantile: float, dof: int) -> float:
    from scipy.special import chdtri  # scipy.stats costs seconds to import; its special functions do not

    return float(chdtri(dof, 1.0 - quantile))


def block_scales(z: np.ndarray) -> np.ndarray:
    """σ_b² (3,) of whitened residuals z (E, 7) per block from the median of ‖z_b‖² (robust to < 50 % outliers)."""
    squares = np.stack([np.einsum("ei,ei->e", z[:, block], z[:, block]) for block in BLOCKS], axis=1)
    scales = np.median(squares, axis=0) / CHI2_MEDIAN
    tiny = np.finfo(float).tiny
    return np.maximum(scales, tiny)


def resolution_floor(measurement: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """σ_b² floors (3,): `RESOLUTION` of the median baseline, of a radian and of the log scale, whitened.

    Exact (synthetic) passes leave residuals of float32 rounding only; without a floor their
    spread would make the rounding of one pass look like an outlier.
    """
    baseline = np.einsum("eij,eij->e", measurement[:, :3, 3:], measurement[:, :3, 3:])
    rho = np.median(baseline * weight[:, 0]) if len(baseline) else 0.0
    return RESOLUTION**2 * np.array([rho, np.median(weight[:, 3]), np.median(weight[:, 6])])


def normalized_costs(
    r: np.ndarray, weight: np.ndarray, kind: np.ndarray, min_class_edges: int, floor: np.ndarray | None = None
) -> np.ndarray:
    """s̃ (E,) = Σ_b ‖√w r‖²_b / σ_b² with the scale of each edge's class (σ_b² ≥ `floor`); 0 for trusted edges."""
    z = np.sqrt(weight) * r
    out = np.zeros(len(r))
    neighbours = kind == EdgeKind.NEIGHBOUR
    loops = kind == EdgeKind.LOOP
    if not (neighbours.any() or loops.any()):
        return out
    base = block_scales(z[neighbours] if neighbours.sum() >= min_class_edges else z[neighbours | loops])
    if floor is not None:
        base = np.maximum(base, floor)
    for mask, own in ((neighbours, False), (loops, True)):
        if not mask.any():
            continue
        scales = np.maximum(base, block_scales(z[mask])) if own and mask.sum() >= min_class_edges else base
        squares = np.stack([np.einsum("ei,ei->e", z[mask][:, b], z[mask][:, b]) for b in BLOCKS], axis=1)
        out[mask] = squares @ (1.0 / scales)
    return out


def robust_weights(
    costs: np.ndarray, kind: np.ndarray, model: OutlierModel, threshold: float | None = None
) -> np.ndarray:
    """ρ'(s̃) per edge: 1 up to τ² (or `threshold`), τ²/s̃ beyond (floored at `min_weight`); trusted edges 1."""
    threshold = model.threshold if threshold is None else threshold
    weights = np.minimum(1.0, threshold / np.maximum(costs, threshold))
    weights = np.maximum(weights, model.min_weight)
    return np.where(kind == EdgeKind.TRUSTED, 1.0, weights)
