"""Window bundle adjustment: Levenberg–Marquardt on robust reprojection residuals, points eliminated by Schur.

Problem conventions are in `bundle_problem` (camera-from-world poses, pixels in K's frame). Here:
- Pose tangent δ = (rho, phi) (6,), translation first, applied on the LEFT of camera-from-world:
  cam_T_world ← [Exp(phi) | rho] · cam_T_world, i.e. p_cam ← Exp(phi) p_cam + rho. This retraction
  equals the SE(3) exponential to first order, so Jacobians and information are those of the left
  perturbation cam_T_world_true = Exp(δ) · cam_T_world. Points update additively in world coordinates.
- Cost = ½ Σ_i ρ(‖e_i‖² / σ_px²) + ½ Σ_q ρ_d(((z_q - d_q) / σ_q)²), e_i the pixel error, ρ Huber
  (threshold `huber_px` on ‖e_i‖ in pixels), solved by IRLS: H = Σ w JᵀJ, w = ρ'.
- An observation whose point has z <= `min_depth` in its camera is excluded (weight 0, no cost) and
  reported in `BundleResult.behind_camera`; a step that pushes a counted observation behind its
  camera is rejected, so the accept test compares costs over the same observations.
- Each iteration: linearise, damp, eliminate points (batched 3x3 inverses), solve the dense reduced
  camera system (6F x 6F, F free poses) by Cholesky, back-substitute points, accept on the gain
  ratio (Nielsen's damping update). No Python loop runs over points or observations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from runtime.tracking.bundle_information import relative_information
from runtime.tracking.bundle_problem import (
    BundleInputError,
    BundleParams,
    BundleProblem,
    BundleResult,
    DepthPrior,
)
from vista_edge.geometry import so3

__all__ = [
    "DEFAULT_PARAMS",
    "BundleInputError",
    "BundleParams",
    "BundleProblem",
    "BundleResult",
    "DepthPrior",
    "bundle_adjust",
    "camera_points",
    "pixel_jacobians",
    "relative_information",
    "retract",
]

_MIN_DIAG, _MAX_DIAG = 1e-6, 1e32  # Marquardt's diag(H) clamp (Ceres' defaults)
DEFAULT_PARAMS = BundleParams()
_PINV_RCOND = 1e-10  # a point's 3x3 block this ill-conditioned is unobserved in some direction: pseudo-inverse


def retract(cam_T_world: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """[Exp(phi) | rho] · cam_T_world for delta = (rho, phi) (..., 6): the left update the solver uses."""
    R_delta = so3.exp(delta[..., 3:])
    out = cam_T_world.copy()
    out[..., :3, :3] = R_delta @ cam_T_world[..., :3, :3]
    out[..., :3, 3] = np.einsum("...ij,...j->...i", R_delta, cam_T_world[..., :3, 3]) + delta[..., :3]
    return out


def camera_points(
    cam_T_world: np.ndarray, points_T: np.ndarray, cam: np.ndarray, point: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """p_cam (3, N) and the rows' rotations (3, 3, N) for N (camera, point) rows; `points_T` (3, P).

    Components come first and rows last (structure of arrays), so every product below is one
    contiguous vector operation over all rows.
    """
    Rt = np.take(cam_T_world[:, :3, :].reshape(-1, 12).T, cam, axis=1)  # rows R00 R01 R02 t0 R10 ...
    X = np.take(points_T, point, axis=1)
    R = Rt.reshape(3, 4, -1)
    return R[:, 0] * X[0] + R[:, 1] * X[1] + R[:, 2] * X[2] + R[:, 3], R[:, :3]


def pixel_jacobians(p_cam: np.ndarray, R: np.ndarray, K: np.ndarray) -> np.ndarray:
    """d (u, v) / d (rho, phi, p_world) (2, 9, N): the left pose perturbation, then the world point.

    d p_cam / d rho = I, d p_cam / d phi = -[p_cam]×, d p_cam / d p_world = R; with a = d uv / d p_cam
    (a row), a·(-[p]× phi) = (p × a)·phi.
    """
    x, y, z = p_cam
    inv_z = 1.0 / z
    x_z, y_z = x * inv_z, y * inv_z
    J = np.empty((2, 9, len(z)))
    J[0, 0], J[0, 1], J[0, 2] = K[0, 0] * inv_z, K[0, 1] * inv_z, -(K[0, 0] * x_z + K[0, 1] * y_z) * inv_z
    J[1, 0], J[1, 1], J[1, 2] = 0.0, K[1, 1] * inv_z, -K[1, 1] * y_z * inv_z
    a = J[:, :3]
    J[:, 3], J[:, 4], J[:, 5] = y * a[:, 2] - z * a[:, 1], z * a[:, 0] - x * a[:, 2], x * a[:, 1] - y * a[:, 0]
    J[:, 6:] = a[:, 0, None] * R[0] + a[:, 1, None] * R[1] + a[:, 2, None] * R[2]
    return J


def _huber(squared: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ρ(s) = s for √s <= k, 2k√s - k² beyond, and the IRLS weight ρ'(s) = min(1, k/√s) (k = inf: plain)."""
    n = np.sqrt(squared)
    kk = np.minimum(k, n)
    return 2.0 * kk * n - kk * kk, np.minimum(1.0, k / np.maximum(n, 1e-300))


@dataclass(frozen=True, eq=False)
class _Layout:
    """Residual blocks (M observations and Q depth priors) in solver order, and where their sums land.

    Blocks are sorted by camera, free cameras first, so each free camera's blocks and all free
    blocks together are contiguous slices. Sums over blocks are `np.bincount` on fixed bins.
    """

    cam: np.ndarray  # (N,)
    point: np.ndarray  # (N,)
    is_obs: np.ndarray  # (N,) bool: an observation (else a depth prior)
    prior_rows: np.ndarray  # (Q,) the prior blocks
    obs_rows: np.ndarray  # (M,) block of observation i (the input order)
    target: np.ndarray  # (2, N): pixels / σ_px, or (depth / σ, 0)
    scale: np.ndarray  # (N,): 1/σ of each block
    k: np.ndarray  # (N,): whitened Huber threshold (inf: plain)
    free: np.ndarray  # (F,) free camera indices
    free_slices: tuple[tuple[int, int], ...]  # each free camera's blocks
    free_blocks: int  # blocks [0, free_blocks) belong to free cameras
    point_bins: np.ndarray  # (12 * N,): row r of block n adds to bin r * P + point
    pair_bins: np.ndarray  # (18 * free_blocks,): entry (i, j) of a block's 6x3 H_cp in the flat (P*3, F*6) H_pc


def _layout(problem: BundleProblem, params: BundleParams) -> _Layout:
    prior = problem.depth_prior or DepthPrior(np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0))
    m, q, n_points, n_cams = len(problem.cam_index), len(prior.cam_index), problem.num_points, problem.num_cameras
    cam = np.concatenate([problem.cam_index, prior.cam_index])
    order = np.argsort(np.where(problem.fixed[cam], n_cams + cam, cam), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(m + q)
    cam, point = cam[order], np.concatenate([problem.point_index, prior.point_index])[order]
    is_obs = order < m
    scale = np.concatenate([np.full(m, 1.0 / params.pixel_sigma_px), 1.0 / prior.sigma])
    target = np.concatenate([problem.pixels.T, np.stack([prior.depth, np.zeros(q)])], axis=1) * scale
    scale, target = scale[order], target[:, order]
    k_obs = np.inf if params.huber_px is None else params.huber_px / params.pixel_sigma_px
    k_prior = np.inf if params.depth_huber_sigma is None else params.depth_huber_sigma
    free = np.flatnonzero(~problem.fixed)
    free_blocks = int(np.count_nonzero(~problem.fixed[cam]))
    lo, hi = np.searchsorted(cam[:free_blocks], free), np.searchsorted(cam[:free_blocks], free, side="right")
    slot_of = np.full(n_cams, -1)
    slot_of[free] = np.arange(len(free))
    i, j = np.divmod(np.arange(18), 3)  # the row-major order of `_outer`'s 6x3 rows
    fp, fs = point[:free_blocks], slot_of[cam[:free_blocks]]
    pair_bins = (3 * fp[None] + j[:, None]) * (6 * len(free)) + 6 * fs[None] + i[:, None]
    return _Layout(
        cam=cam,
        point=point,
        is_obs=is_obs,
        prior_rows=np.flatnonzero(~is_obs),
        obs_rows=rank[:m],
        target=target,
        scale=scale,
        k=np.where(is_obs, k_obs, k_prior),
        free=free,
        free_slices=tuple(zip(lo.tolist(), hi.tolist(), strict=True)),
        free_blocks=free_blocks,
        point_bins=(np.arange(12)[:, None] * n_points + point[None]).ravel(),
        pair_bins=pair_bins.ravel(),
    )


def _residuals(layout: _Layout, poses: np.ndarray, points_T: np.ndarray, K: np.ndarray, min_depth: float):
    """Whitened residuals (2, N), p_cam (3, N), rotations (3, 3, N) and the counted mask (N,) at one state."""
    p_cam, R = camera_points(poses, points_T, layout.cam, layout.point)
    x, y, z = p_cam
    in_front = z > min_depth
    inv_z = 1.0 / np.where(in_front, z, 1.0)
    r = np.empty((2, len(z)))
    r[0] = (K[0, 0] * x + K[0, 1] * y) * inv_z + K[0, 2]
    r[1] = K[1, 1] * y * inv_z + K[1, 2]
    q = layout.prior_rows
    r[0, q], r[1, q] = z[q], 0.0
    r *= layout.scale
    r -= layout.target
    valid = in_front
    valid[q] = True
    r *= valid
    return r, p_cam, R, valid


def _cost(layout: _Layout, r: np.ndarray, counted: np.ndarray) -> float:
    rho, _ = _huber(r[0] ** 2 + r[1] ** 2, layout.k)
    return 0.5 * float(rho[counted].sum())


@dataclass(frozen=True, eq=False)
class _Linear:
    """The IRLS normal equations at one state, split for the Schur complement (free cameras only)."""

    cost: float
    residuals: np.ndarray  # (2, N) whitened, before the IRLS weights
    valid: np.ndarray  # (N,)
    H_cc: np.ndarray  # (F, 6, 6)
    H_pp: np.ndarray  # (P, 3, 3)
    H_pc: np.ndarray  # (P*3, F*6) dense, point-major: a window's cameras see most of its points
    g_c: np.ndarray  # (F*6,)
    g_p: np.ndarray  # (P, 3)


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Σ_k a_k b_kᵀ per row for a (2, i, N), b (2, j, N): (i*j, N)."""
    out = a[0][:, None] * b[0][None]
    out += a[1][:, None] * b[1][None]
    return out.reshape(-1, a.shape[-1])


def _linearise(
    layout: _Layout, poses: np.ndarray, points_T: np.ndarray, K: np.ndarray, min_depth: float, evaluated=None
) -> _Linear:
    """The normal equations at (poses, points_T); `evaluated`: that state's `_residuals`, when already known."""
    r, p_cam, R, valid = evaluated or _residuals(layout, poses, points_T, K, min_depth)
    rho, w = _huber(r[0] ** 2 + r[1] ** 2, layout.k)
    J = pixel_jacobians(np.where(p_cam[2] > min_depth, p_cam, 1.0), R, K)  # prior rows are overwritten below
    # Depth prior: d z / d p_cam = e3, so d z / d (rho, phi) = (0, 0, 1, y, -x, 0) and d z / d p_world = R[2].
    q = layout.prior_rows
    J[:, :, q] = 0.0
    J[0, 2, q], J[0, 3, q], J[0, 4, q], J[0, 6:, q] = 1.0, p_cam[1, q], -p_cam[0, q], R[2][:, q].T
    root_w = np.sqrt(np.where(valid, w, 0.0))
    J *= root_w * layout.scale
    r_w = r * root_w
    n_free, n_points = len(layout.free), len(points_T[0])
    H_cc, g_c = np.empty((n_free, 6, 6)), np.empty((n_free, 6))
    for f, (lo, hi) in enumerate(layout.free_slices):  # a few cameras; each sum is one matrix product
        A0, A1 = J[0, :6, lo:hi], J[1, :6, lo:hi]
        H_cc[f] = A0 @ A0.T + A1 @ A1.T
        g_c[f] = A0 @ r_w[0, lo:hi] + A1 @ r_w[1, lo:hi]
    g_p = J[0, 6:] * r_w[0] + J[1, 6:] * r_w[1]
    per_point = np.concatenate([_outer(J[:, 6:], J[:, 6:]), g_p]).ravel()
    pts = np.bincount(layout.point_bins, per_point, minlength=12 * n_points).reshape(12, n_points).T
    nf = layout.free_blocks
    pairs = _outer(J[:, :6, :nf], J[:, 6:, :nf]).ravel()
    H_pc = np.bincount(layout.pair_bins, pairs, minlength=n_points * 3 * n_free * 6)
    return _Linear(
        cost=0.5 * float(rho[valid].sum()),
        residuals=r,
        valid=valid,
        H_cc=H_cc,
        H_pp=np.ascontiguousarray(pts[:, :9]).reshape(n_points, 3, 3),
        H_pc=H_pc.reshape(n_points * 3, n_free * 6),
        g_c=g_c.ravel(),
        g_p=np.ascontiguousarray(pts[:, 9:]),
    )


def _inverse3(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched inverse of symmetric 3x3 blocks (P, 3, 3) by the adjugate, and how well each is conditioned.

    The second array is det / (trace / 3)³ (1 for a multiple of I, <= 0 for an indefinite block);
    rows where it is small hold garbage and are the caller's to handle.
    """
    a, b, c, d, e, f = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 1, 1], A[:, 1, 2], A[:, 2, 2]
    adj = np.empty_like(A)
    adj[:, 0, 0], adj[:, 0, 1], adj[:, 0, 2] = d * f - e * e, c * e - b * f, b * e - c * d
    adj[:, 1, 1], adj[:, 1, 2], adj[:, 2, 2] = a * f - c * c, b * c - a * e, a * d - b * b
    adj[:, 1, 0], adj[:, 2, 0], adj[:, 2, 1] = adj[:, 0, 1], adj[:, 0, 2], adj[:, 1, 2]
    det = a * adj[:, 0, 0] + b * adj[:, 0, 1] + c * adj[:, 0, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return adj / det[:, None, None], det / ((a + d + f) / 3.0) ** 3


def _block_diag(blocks: np.ndarray) -> np.ndarray:
    n = len(blocks)
    out = np.zeros((n, 6, n, 6))
    out[np.arange(n), :, np.arange(n), :] = blocks
    return out.reshape(6 * n, 6 * n)


def _reduced(lin: _Linear, H_pp_inverse: np.ndarray, H_cc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S = H_cc - H_cp H_pp⁻¹ H_pc and Y = H_pp⁻¹ H_pc (P*3, F*6), with the points' blocks inverted as given.

    Point-major H_pc makes Y one batched 3x3 product and S one matrix product, with no copies.
    """
    n_points = len(H_pp_inverse)
    Y = np.matmul(H_pp_inverse, lin.H_pc.reshape(n_points, 3, -1)).reshape(lin.H_pc.shape)
    return _block_diag(H_cc) - lin.H_pc.T @ Y, Y


def _solve(lin: _Linear, damping: float) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The damped step (free camera deltas (F, 6), point deltas (P, 3)) and its predicted decrease."""
    eye3, eye6 = np.arange(3), np.arange(6)
    D_c = np.clip(lin.H_cc[:, eye6, eye6], _MIN_DIAG, _MAX_DIAG)
    D_p = np.clip(lin.H_pp[:, eye3, eye3], _MIN_DIAG, _MAX_DIAG)
    H_cc, H_pp = lin.H_cc.copy(), lin.H_pp.copy()
    H_cc[:, eye6, eye6] += damping * D_c
    H_pp[:, eye3, eye3] += damping * D_p
    H_pp_inverse, conditioning = _inverse3(H_pp)
    if not np.all(conditioning > 0):
        return None
    S, Y = _reduced(lin, H_pp_inverse, H_cc)
    d_c = np.zeros(0)
    if len(S):  # no free camera: a structure-only refinement
        try:
            d_c = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), lin.g_c - Y.T @ lin.g_p.ravel())
        except scipy.linalg.LinAlgError:
            return None
    d_p = -np.einsum("pij,pj->pi", H_pp_inverse, lin.g_p + (lin.H_pc @ d_c).reshape(-1, 3))
    linear = float(lin.g_c @ d_c + np.sum(lin.g_p * d_p))
    damped = float(D_c.ravel() @ d_c**2 + np.sum(D_p * d_p**2))
    return d_c.reshape(-1, 6), d_p, 0.5 * (damping * damped - linear)


def _camera_information(lin: _Linear, layout: _Layout, num_cameras: int) -> np.ndarray:
    """The undamped Schur complement, a point's unobserved directions dropped (pseudo-inverse)."""
    inverse, conditioning = _inverse3(lin.H_pp)
    weak = ~(conditioning >= _PINV_RCOND)  # NaN: an unobserved point (zero block)
    if weak.any():
        inverse[weak] = np.linalg.pinv(lin.H_pp[weak], rcond=_PINV_RCOND, hermitian=True)
    S, _ = _reduced(lin, inverse, lin.H_cc)
    index = (6 * layout.free[:, None] + np.arange(6)).ravel()
    out = np.zeros((6 * num_cameras, 6 * num_cameras))
    out[np.ix_(index, index)] = 0.5 * (S + S.T)
    return out


def _trial(
    layout: _Layout, lin: _Linear, poses: np.ndarray, points_T: np.ndarray, step, K: np.ndarray, min_depth: float
):
    """(gain ratio, poses, points, residuals, cost) after `step`; None if it pushes a counted observation behind."""
    d_c, d_p, predicted = step
    new_poses = poses.copy()
    new_poses[layout.free] = retract(poses[layout.free], d_c)
    new_points = points_T + d_p.T
    evaluated = _residuals(layout, new_poses, new_points, K, min_depth)
    if np.any(lin.valid & ~evaluated[3]):
        return None
    new_cost = _cost(layout, evaluated[0], lin.valid)
    return (lin.cost - new_cost) / predicted, new_poses, new_points, evaluated, new_cost


def bundle_adjust(problem: BundleProblem, params: BundleParams = DEFAULT_PARAMS) -> BundleResult:
    """Refine the free poses and all points of `problem` (see the module docstring for the method)."""
    layout = _layout(problem, params)
    K, min_depth = problem.K, params.min_depth
    poses, points = problem.cam_T_world.copy(), problem.points.T.copy()  # points (3, P) inside
    lin = _linearise(layout, poses, points, K, min_depth)
    cost_initial, damping, nu = lin.cost, params.damping_initial, 2.0
    iterations = accepted = 0
    rounding = np.finfo(float).eps * len(layout.cam)  # a cost decrease below this is float noise
    stop = "iterations"
    if not lin.valid.any():
        stop = "no_residuals"
    while stop == "iterations" and iterations < params.iterations:
        iterations += 1
        step = _solve(lin, damping)
        if step is not None and step[2] <= params.function_tolerance * lin.cost + rounding:
            stop = "converged"  # the model itself promises no real decrease: a minimum
            break
        trial = None if step is None else _trial(layout, lin, poses, points, step, K, min_depth)
        if trial is not None and trial[0] > params.min_gain_ratio:
            gain, poses, points, evaluated, new_cost = trial
            accepted += 1
            converged = lin.cost - new_cost <= params.function_tolerance * lin.cost
            lin = _linearise(layout, poses, points, K, min_depth, evaluated)
            damping *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
            nu = 2.0
            stop = "converged" if converged else stop
        else:
            damping *= nu
            nu *= 2.0
            stop = "damping_limit" if damping > params.damping_max else stop
    r, rows = lin.residuals, layout.obs_rows
    valid_obs = lin.valid[rows]
    residual_px = np.where(valid_obs, np.hypot(r[0, rows], r[1, rows]) * params.pixel_sigma_px, np.inf)
    return BundleResult(
        cam_T_world=poses,
        points=points.T.copy(),
        residual_px=residual_px,
        behind_camera=~valid_obs,
        cost_initial=cost_initial,
        cost_final=lin.cost,
        iterations=iterations,
        accepted_steps=accepted,
        stop_reason=stop,
        camera_information=_camera_information(lin, layout, problem.num_cameras),
        fixed=problem.fixed.copy(),
    )
