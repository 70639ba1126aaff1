"""The value objects of a window bundle adjustment: the problem, the solver settings and the result.

Conventions, shared with `bundle_adjustment`:
- `cam_T_world` (C, 4, 4) rigid, camera-from-world: p_cam = R p_world + t. Units of t and of the
  points are the caller's (metres once an anchor gave scale; VO units before).
- `pixels` (M, 2) are (u, v) in the pixel frame of `K` (3, 3), u = fx x/z + s y/z + cx, v = fy y/z + cy.
- Observation i sees point `point_index[i]` in camera `cam_index[i]`.
- `fixed` (C,) marks the gauge: those poses are returned bit-identical. A monocular window fixed by
  one pose still has a free scale; fix two poses (their distance sets the scale) or give depth priors.
Every check runs in `__post_init__`, so a solver never sees a malformed problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.errors import VistaEdgeError

#: Rotation blocks may deviate from orthonormal by this much (a pose from float32 math passes).
ROTATION_TOLERANCE = 1e-5


class BundleInputError(VistaEdgeError, ValueError):
    """A bundle problem or its settings are malformed (shapes, indices, gauge, intrinsics)."""


def _array(name: str, value, shape: tuple[int | None, ...], dtype=float) -> np.ndarray:
    """`value` as an array of `dtype` with `shape` (None: any length), or a one-line error."""
    array = np.asarray(value)
    if array.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, array.shape, strict=True)):
        want = "(" + ", ".join("N" if n is None else str(n) for n in shape) + ")"
        raise BundleInputError(f"{name} has shape {array.shape}, expected {want}: pass an array of that shape")
    if dtype is int:
        if array.size and not np.issubdtype(array.dtype, np.integer):
            raise BundleInputError(f"{name} has dtype {array.dtype}: pass integer indices")
        return array.astype(np.intp, copy=False)
    if dtype is bool:
        if array.dtype != bool:
            raise BundleInputError(f"{name} has dtype {array.dtype}: pass a boolean mask")
        return array
    array = array.astype(np.float64, copy=False)
    if not np.all(np.isfinite(array)):
        raise BundleInputError(f"{name} holds NaN or inf: drop those entries before the bundle adjustment")
    return array


def _check_indices(name: str, index: np.ndarray, count: int, what: str) -> None:
    if index.size and (index.min() < 0 or index.max() >= count):
        raise BundleInputError(f"{name} points outside 0..{count - 1} ({what}): pass indices into the {what} arrays")


@dataclass(frozen=True, eq=False)
class DepthPrior:
    """Row q: point `point_index[q]` lies at depth z = `depth[q]` in camera `cam_index[q]`, std `sigma[q]`.

    Depth and sigma are in the poses' units (an anchor's depth, once its scale is known). The residual
    (z - depth) / sigma enters the cost with its own Huber kernel (`BundleParams.depth_huber_sigma`).
    """

    cam_index: np.ndarray  # (Q,) int
    point_index: np.ndarray  # (Q,) int
    depth: np.ndarray  # (Q,) > 0
    sigma: np.ndarray  # (Q,) > 0

    def __post_init__(self) -> None:
        cam = _array("depth_prior.cam_index", self.cam_index, (None,), int)
        q = len(cam)
        object.__setattr__(self, "cam_index", cam)
        object.__setattr__(self, "point_index", _array("depth_prior.point_index", self.point_index, (q,), int))
        for name in ("depth", "sigma"):
            value = _array(f"depth_prior.{name}", getattr(self, name), (q,))
            if np.any(value <= 0):
                raise BundleInputError(f"depth_prior.{name} must be > 0: drop rows with a non-positive {name}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True, eq=False)
class BundleProblem:
    """One window: C poses, P points, M observations (see the module docstring for conventions)."""

    cam_T_world: np.ndarray  # (C, 4, 4)
    points: np.ndarray  # (P, 3) world points
    cam_index: np.ndarray  # (M,) int
    point_index: np.ndarray  # (M,) int
    pixels: np.ndarray  # (M, 2)
    K: np.ndarray  # (3, 3)
    fixed: np.ndarray  # (C,) bool, at least one True
    depth_prior: DepthPrior | None = None

    def __post_init__(self) -> None:
        poses = _array("cam_T_world", self.cam_T_world, (None, 4, 4))
        c = len(poses)
        if c == 0:
            raise BundleInputError("cam_T_world is empty: pass at least one pose")
        R = poses[:, :3, :3]
        if not np.allclose(poses[:, 3], [0.0, 0.0, 0.0, 1.0]) or not np.allclose(
            R @ np.swapaxes(R, 1, 2), np.eye(3), atol=ROTATION_TOLERANCE
        ):
            raise BundleInputError("cam_T_world holds a non-rigid pose: pass rotations with last row [0, 0, 0, 1]")
        if np.any(np.linalg.det(R) < 0):
            raise BundleInputError("cam_T_world holds a reflection (det R < 0): pass proper rotations")
        points = _array("points", self.points, (None, 3))
        cam = _array("cam_index", self.cam_index, (None,), int)
        m = len(cam)
        point = _array("point_index", self.point_index, (m,), int)
        pixels = _array("pixels", self.pixels, (m, 2))
        K = _array("K", self.K, (3, 3))
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0 or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise BundleInputError("K is not a pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        fixed = _array("fixed", self.fixed, (c,), bool)
        if not fixed.any():
            raise BundleInputError("no pose is fixed: mark at least one (two, or one plus depth priors, for scale)")
        _check_indices("cam_index", cam, c, "cam_T_world")
        _check_indices("point_index", point, len(points), "points")
        prior = self.depth_prior
        if prior is not None:
            if not isinstance(prior, DepthPrior):
                raise BundleInputError("depth_prior must be a DepthPrior or None")
            _check_indices("depth_prior.cam_index", prior.cam_index, c, "cam_T_world")
            _check_indices("depth_prior.point_index", prior.point_index, len(points), "points")
        for name, value in [("cam_T_world", poses), ("points", points), ("cam_index", cam), ("point_index", point)]:
            object.__setattr__(self, name, value)
        for name, value in [("pixels", pixels), ("K", K), ("fixed", fixed)]:
            object.__setattr__(self, name, value)

    @property
    def num_cameras(self) -> int:
        return len(self.cam_T_world)

    @property
    def num_points(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class BundleParams:
    """Levenberg–Marquardt settings (Ceres-like defaults; DSO runs a handful of iterations per keyframe).

    `huber_px`: the Huber kernel's threshold on an observation's reprojection error norm, in pixels;
    None runs plain least squares. `pixel_sigma_px`: the standard deviation of a pixel coordinate;
    residuals are divided by it, so the cost is a chi-square and the information is in 1/units².
    Damping: (H + λ D) δ = -g with D = diag(H) clamped to [1e-6, 1e32] (Marquardt, as Ceres).
    """

    iterations: int = 6  # linearise-solve-evaluate rounds; a rejected step counts as one
    huber_px: float | None = 2.0
    pixel_sigma_px: float = 1.0
    depth_huber_sigma: float | None = 3.0  # the depth priors' Huber threshold, in units of their sigma
    damping_initial: float = 1e-4
    damping_max: float = 1e12  # past this the solver stops (no step reduces the cost)
    min_gain_ratio: float = 1e-3  # accept a step when actual / predicted decrease exceeds this
    function_tolerance: float = 1e-6  # converged when an accepted step lowers the cost by less than this fraction
    min_depth: float = 1e-6  # observations of points at z <= min_depth are excluded (poses' units)

    def __post_init__(self) -> None:
        if not isinstance(self.iterations, int | np.integer) or self.iterations < 0:
            raise BundleInputError(f"iterations must be an integer >= 0, got {self.iterations!r}")
        for name in ("huber_px", "depth_huber_sigma"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise BundleInputError(f"{name} must be > 0 or None (plain least squares), got {value!r}")
        positive = ("pixel_sigma_px", "damping_initial", "damping_max", "function_tolerance", "min_depth")
        for name in positive:
            if not getattr(self, name) > 0:
                raise BundleInputError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.min_gain_ratio < 1:
            raise BundleInputError(f"min_gain_ratio must be in [0, 1), got {self.min_gain_ratio!r}")


@dataclass(frozen=True, eq=False)
class BundleResult:
    """The adjusted window and what the solver saw.

    `camera_information` (6C, 6C): the Schur-reduced camera Hessian Σ JᵀWJ (points marginalised, IRLS
    weights frozen) at the solution, block [6a:6a+6, 6b:6b+6] for cameras a, b in tangent order
    (rho, phi) of the left perturbation; rows and columns of fixed poses are zero. Its units are those
    of the whitened cost: 1/(pose units)² for rho, 1/rad² for phi, with pixels of std `pixel_sigma_px`.
    """

    cam_T_world: np.ndarray  # (C, 4, 4), fixed poses bit-identical to the input
    points: np.ndarray  # (P, 3)
    residual_px: np.ndarray  # (M,) final reprojection error norm, pixels; inf where behind_camera
    behind_camera: np.ndarray  # (M,) bool: excluded at the solution (z <= min_depth)
    cost_initial: float  # the robust cost (see `bundle_adjustment`) at the input, counted observations only
    cost_final: float
    iterations: int  # LM iterations run: accepted and rejected steps
    accepted_steps: int
    stop_reason: str  # "converged" | "iterations" | "damping_limit" | "no_residuals"
    camera_information: np.ndarray  # (6C, 6C)
    fixed: np.ndarray  # (C,) bool, as given
