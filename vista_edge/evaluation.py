"""Absolute trajectory error (ATE): timestamp association, Umeyama alignment, error statistics.

Follows evo's `evo_ape tum REF EST --align [--correct_scale]` exactly (nearest-timestamp
association walked from the shorter trajectory, Umeyama 1991 on camera centres, translation
error) so numbers are comparable with published results. Monocular estimates need `sim3`
(scale is unobservable); metric ones can use `se3`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from vista_edge.errors import InputError
from vista_edge.geometry import so3
from vista_edge.trajectory import Trajectory

AlignMode = Literal["sim3", "se3", "none"]
ALIGN_MODES: tuple[AlignMode, ...] = ("sim3", "se3", "none")
DEFAULT_MAX_DT = 0.01  # seconds; evo's default association tolerance


@dataclass(frozen=True)
class Alignment:
    """`p_ref ≈ scale * rotation @ p_est + translation` (Umeyama's c, R, t)."""

    rotation: np.ndarray
    translation: np.ndarray
    scale: float

    def apply(self, points_xyz: np.ndarray) -> np.ndarray:
        """Map (N, 3) estimated points into the reference frame."""
        return self.scale * points_xyz @ self.rotation.T + self.translation


IDENTITY_ALIGNMENT = Alignment(np.eye(3), np.zeros(3), 1.0)


@dataclass(frozen=True)
class AteResult:
    """Per-pair translation errors after alignment, with the aligned positions for plotting.

    `errors` (M,) in reference units; `est_aligned_xyz` and `ref_xyz` (M, 3); `timestamps` (M,) of the
    estimate's matched poses.
    """

    errors: np.ndarray
    alignment: Alignment
    timestamps: np.ndarray
    est_aligned_xyz: np.ndarray
    ref_xyz: np.ndarray

    @property
    def pairs(self) -> int:
        return len(self.errors)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.errors**2)))

    @property
    def mean(self) -> float:
        return float(np.mean(self.errors))

    @property
    def median(self) -> float:
        return float(np.median(self.errors))

    @property
    def max(self) -> float:
        return float(np.max(self.errors))

    @property
    def min(self) -> float:
        return float(np.min(self.errors))

    @property
    def std(self) -> float:
        return float(np.std(self.errors))

    def summary(self) -> dict[str, float | int]:
        """The statistics as plain numbers (the `--json` object of `vista-edge eval`)."""
        return {
            "ate_rmse": self.rmse,
            "ate_mean": self.mean,
            "ate_median": self.median,
            "ate_max": self.max,
            "ate_min": self.min,
            "ate_std": self.std,
            "pairs": self.pairs,
            "scale": self.alignment.scale,
        }


def match_timestamps(stamps_short: np.ndarray, stamps_long: np.ndarray, max_dt: float) -> tuple[np.ndarray, np.ndarray]:
    """For each short stamp, the nearest long stamp within `max_dt` (evo's `matching_time_indices`).

    Both arrays must be increasing. Ties go to the earlier long stamp; a long stamp may be matched twice.
    Returns index arrays (into short, into long) of equal length.
    """
    upper = np.minimum(np.searchsorted(stamps_long, stamps_short, side="right"), len(stamps_long) - 1)
    diff_upper = stamps_long[upper] - stamps_short
    diff_lower = np.where(upper > 0, stamps_short - stamps_long[np.maximum(upper - 1, 0)], np.inf)
    take_upper = (diff_upper <= max_dt) & (diff_upper < diff_lower)
    take_lower = ~take_upper & (diff_lower <= max_dt) & (diff_lower <= diff_upper)
    in_range = (stamps_short >= stamps_long[0] - max_dt) & (stamps_short <= stamps_long[-1] + max_dt)
    keep = in_range & (take_upper | take_lower)
    long_index = np.where(take_upper, upper, upper - 1)
    return np.flatnonzero(keep), long_index[keep]


@dataclass(frozen=True)
class Association:
    """Matched pose pairs: `est.world_T_cam[est_index[k]]` pairs with `ref.world_T_cam[ref_index[k]]`."""

    est_index: np.ndarray
    ref_index: np.ndarray

    def __len__(self) -> int:
        return len(self.est_index)


def associate(est: Trajectory, ref: Trajectory, *, max_dt: float = DEFAULT_MAX_DT) -> Association:
    """Pair poses by nearest timestamp, walked from the shorter trajectory as evo does."""
    if not max_dt >= 0:
        raise InputError(f"max time difference must be >= 0 s, got {max_dt}: pass a tolerance in seconds")
    est_longer = len(est) > len(ref)
    short, long = (ref, est) if est_longer else (est, ref)
    short_index, long_index = match_timestamps(short.timestamps, long.timestamps, max_dt)
    if short_index.size == 0:
        raise InputError(
            f"no timestamps of the estimate match the reference within {max_dt} s: "
            "check that both files use the same clock, or raise --max-dt"
        )
    return Association(long_index, short_index) if est_longer else Association(short_index, long_index)


def umeyama(src_xyz: np.ndarray, dst_xyz: np.ndarray, *, with_scale: bool) -> Alignment:
    """Least-squares `dst ≈ c R src + t` (Umeyama 1991, eqs. 34-43) for (N, 3) point sets."""
    if src_xyz.shape != dst_xyz.shape or src_xyz.ndim != 2 or src_xyz.shape[1] != 3:
        raise InputError(f"alignment needs two (N, 3) point sets, got {src_xyz.shape} and {dst_xyz.shape}")
    mean_src = src_xyz.mean(axis=0)
    mean_dst = dst_xyz.mean(axis=0)
    centred_src = src_xyz - mean_src
    centred_dst = dst_xyz - mean_dst
    variance_src = np.sum(centred_src**2) / len(src_xyz)
    covariance = centred_dst.T @ centred_src / len(src_xyz)
    rotation, signed = so3.polar(covariance)  # U diag(1, 1, ±1) Vᵀ, the reflection fix of eq. 43
    if np.count_nonzero(np.abs(signed) > np.finfo(signed.dtype).eps) < 2:
        raise InputError(
            f"cannot align {len(src_xyz)} matched positions: they are (nearly) collinear or identical; "
            "use --align none or a longer trajectory"
        )
    scale = float(np.sum(signed) / variance_src) if with_scale else 1.0
    translation = mean_dst - scale * rotation @ mean_src
    return Alignment(rotation, translation, scale)


def evaluate_ate(
    est: Trajectory, ref: Trajectory, *, align: AlignMode = "sim3", max_dt: float = DEFAULT_MAX_DT
) -> AteResult:
    """ATE of `est` against `ref` after associating timestamps and aligning with `align`."""
    if align not in ALIGN_MODES:
        raise InputError(f"unknown alignment {align!r}: choose one of {', '.join(ALIGN_MODES)}")
    pairs = associate(est, ref, max_dt=max_dt)
    est_xyz = est.positions_xyz[pairs.est_index]
    ref_xyz = ref.positions_xyz[pairs.ref_index]
    alignment = IDENTITY_ALIGNMENT if align == "none" else umeyama(est_xyz, ref_xyz, with_scale=align == "sim3")
    est_aligned = alignment.apply(est_xyz)
    errors = np.linalg.norm(est_aligned - ref_xyz, axis=1)
    return AteResult(errors, alignment, est.timestamps[pairs.est_index], est_aligned, ref_xyz)
