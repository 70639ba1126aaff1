"""The window bundle adjustment: accuracy on noisy views, the gauge, the robust kernel, Jacobians, information.

Every scene is synthetic and seeded: cameras on an arc looking at a box of points, the first camera
at the world origin (so scaling the world about the origin keeps it fixed).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.tracking import bundle_adjustment as ba
from runtime.tracking.bundle_adjustment import (
    BundleInputError,
    BundleParams,
    BundleProblem,
    DepthPrior,
    bundle_adjust,
    camera_points,
    pixel_jacobians,
    relative_information,
    retract,
)
from vista_edge.geometry import so3

K = np.array([[420.0, 0.0, 320.0], [0.0, 410.0, 240.0], [0.0, 0.0, 1.0]])
seeds = st.integers(min_value=0, max_value=2**31 - 1)


@dataclasses.dataclass(frozen=True)
class Scene:
    poses: np.ndarray  # (C, 4, 4) true cam_T_world, poses[0] = identity
    points: np.ndarray  # (P, 3)
    cam_index: np.ndarray
    point_index: np.ndarray
    clean: np.ndarray  # (M, 2) noise-free pixels


def _look_at(center: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = (target - center) / np.linalg.norm(target - center)
    x = np.cross([0.0, -1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z])
    T[:3, 3] = -T[:3, :3] @ center
    return T


def make_scene(rng: np.random.Generator, cams: int = 6, points: int = 300, arc: float = 0.8) -> Scene:
    """`cams` cameras on an arc of radius 4 around a 3 m box of points; observations inside the image."""
    angles = np.linspace(-arc / 2, arc / 2, cams)
    centers = np.stack([4 * np.sin(angles), 0.2 * rng.standard_normal(cams), -4 * np.cos(angles)], 1)
    poses = np.stack([_look_at(c, np.zeros(3)) for c in centers])
    world = rng.uniform(-1.5, 1.5, (points, 3))
    # Re-express everything in camera 0's frame: camera 0 becomes the identity.
    cam0 = poses[0]
    poses = poses @ np.linalg.inv(cam0)
    world = world @ cam0[:3, :3].T + cam0[:3, 3]
    cam, point = (a.ravel() for a in np.meshgrid(np.arange(cams), np.arange(points), indexing="ij"))
    p_cam, _ = camera_points(poses, world.T, cam, point)
    uv = np.stack([K[0, 0] * p_cam[0] / p_cam[2] + K[0, 2], K[1, 1] * p_cam[1] / p_cam[2] + K[1, 2]], 1)
    inside = (uv[:, 0] > 0) & (uv[:, 0] < 640) & (uv[:, 1] > 0) & (uv[:, 1] < 480) & (p_cam[2] > 0.5)
    return Scene(poses, world, cam[inside], point[inside], uv[inside])


def perturbed(scene: Scene, rng: np.random.Generator, fixed: np.ndarray, pose_sigma=0.05, point_sigma=0.05):
    """Initial guesses: free poses moved by rho ~ N(0, pose_sigma), phi ~ N(0, pose_sigma / 2) rad; points too."""
    delta = np.concatenate(
        [pose_sigma * rng.standard_normal((len(fixed), 3)), pose_sigma / 2 * rng.standard_normal((len(fixed), 3))], 1
    )
    poses = scene.poses.copy()
    poses[~fixed] = retract(scene.poses[~fixed], delta[~fixed])
    return poses, scene.points + point_sigma * rng.standard_normal(scene.points.shape)


def problem_for(scene, poses, points, pixels, fixed, depth_prior=None, keep=None) -> BundleProblem:
    keep = np.ones(len(pixels), bool) if keep is None else keep
    return BundleProblem(
        poses, points, scene.cam_index[keep], scene.point_index[keep], pixels[keep], K, fixed, depth_prior
    )


def pose_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Largest translation (pose units) and rotation (rad) error of camera-from-world poses."""
    rotation = so3.log(estimate[:, :3, :3] @ np.swapaxes(truth[:, :3, :3], 1, 2))
    return float(np.abs(estimate[:, :3, 3] - truth[:, :3, 3]).max()), float(np.linalg.norm(rotation, axis=1).max())


def two_fixed(cams: int) -> np.ndarray:
    fixed = np.zeros(cams, bool)
    fixed[[0, cams - 1]] = True
    return fixed


# --- accuracy -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_poses_and_points_from_noisy_views(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = make_scene(rng)
    fixed = two_fixed(6)
    poses, points = perturbed(scene, rng, fixed)
    pixels = scene.clean + 0.5 * rng.standard_normal(scene.clean.shape)
    result = bundle_adjust(problem_for(scene, poses, points, pixels, fixed), BundleParams(iterations=10))
    # ‖e‖ of 2-D noise with σ = 0.5 px has RMS 0.71 px before fitting, a little less after (dof).
    rms = float(np.sqrt(np.mean(result.residual_px**2)))
    assert 0.55 < rms < 0.75, rms
    t0, r0 = pose_errors(poses, scene.poses)
    t1, r1 = pose_errors(result.cam_T_world, scene.poses)
    assert t1 < t0 / 20 and r1 < r0 / 20, (t0, t1, r0, r1)
    assert np.abs(result.points - scene.points).max() < 0.05
    assert result.cost_final < result.cost_initial / 50
    assert not result.behind_camera.any()


@given(seed=seeds)
@settings(max_examples=10, deadline=None)
def test_cost_never_increases(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, cams=4, points=60)
    fixed = two_fixed(4)
    poses, points = perturbed(scene, rng, fixed, pose_sigma=0.1, point_sigma=0.1)
    pixels = scene.clean + rng.standard_normal(scene.clean.shape)
    result = bundle_adjust(problem_for(scene, poses, points, pixels, fixed))
    assert result.cost_final <= result.cost_initial
    assert result.iterations <= BundleParams().iterations
    assert np.all(np.isfinite(result.cam_T_world)) and np.all(np.isfinite(result.points))


def test_a_window_at_its_minimum_stops_at_once_and_stays_put() -> None:
    rng = np.random.default_rng(12)
    scene = make_scene(rng, cams=4, points=80)
    result = bundle_adjust(problem_for(scene, scene.poses, scene.points, scene.clean, two_fixed(4)))
    assert result.stop_reason == "converged" and result.iterations == 1 and result.accepted_steps == 0
    np.testing.assert_array_equal(result.cam_T_world, scene.poses)
    np.testing.assert_array_equal(result.points, scene.points)
    assert result.cost_final == result.cost_initial < 1e-12


# --- gauge -------------------------------------------------------------------------------------------------


def test_fixed_poses_come_back_bit_identical() -> None:
    rng = np.random.default_rng(3)
    scene = make_scene(rng)
    fixed = np.array([True, False, True, False, False, True])
    poses, points = perturbed(scene, rng, np.zeros(6, bool))  # the fixed ones are off the truth too
    pixels = scene.clean + 0.5 * rng.standard_normal(scene.clean.shape)
    result = bundle_adjust(problem_for(scene, poses, points, pixels, fixed))
    assert np.array_equal(result.cam_T_world[fixed], poses[fixed])
    assert not np.array_equal(result.cam_T_world[~fixed], poses[~fixed])
    assert np.all(result.camera_information.reshape(6, 6, 6, 6)[fixed] == 0)


def _scaled(scene: Scene, poses: np.ndarray, points: np.ndarray, s: float):
    """The same views with the world scaled by s about camera 0 (at the origin): reprojection is unchanged."""
    poses = poses.copy()
    poses[:, :3, 3] *= s
    return poses, points * s


def _scale_ratio(result_poses: np.ndarray, scene: Scene) -> float:
    return float(np.linalg.norm(result_poses[-1, :3, 3]) / np.linalg.norm(scene.poses[-1, :3, 3]))


def test_one_fixed_pose_plus_depth_priors_pins_the_scale() -> None:
    rng = np.random.default_rng(4)
    scene = make_scene(rng)
    fixed = np.zeros(6, bool)
    fixed[0] = True
    poses, points = _scaled(scene, *perturbed(scene, rng, fixed), 1.25)
    pixels = scene.clean + 0.5 * rng.standard_normal(scene.clean.shape)
    # An anchor's depth for 40 points in camera 0, 2 % noise.
    chosen = rng.choice(np.unique(scene.point_index[scene.cam_index == 0]), 40, replace=False)
    depth = scene.points[chosen, 2] * (1 + 0.02 * rng.standard_normal(40))
    prior = DepthPrior(np.zeros(40, int), chosen, depth, 0.02 * depth)
    params = BundleParams(iterations=15)
    pinned = bundle_adjust(problem_for(scene, poses, points, pixels, fixed, prior), params)
    assert abs(_scale_ratio(pinned.cam_T_world, scene) - 1.0) < 0.01
    assert pose_errors(pinned.cam_T_world, scene.poses)[0] < 0.02
    # Without the priors the window keeps whatever scale it started with (documented: fix two poses).
    free = bundle_adjust(problem_for(scene, poses, points, pixels, fixed), params)
    assert _scale_ratio(free.cam_T_world, scene) > 1.15
    assert np.sqrt(np.mean(free.residual_px**2)) < 0.8  # it fits the pixels all the same


def test_scale_free_window_has_a_null_direction_and_relative_information_says_so() -> None:
    rng = np.random.default_rng(5)
    scene = make_scene(rng)
    one = np.zeros(6, bool)
    one[0] = True
    problem = problem_for(scene, scene.poses, scene.points, scene.clean, one)
    information = bundle_adjust(problem).camera_information
    # Scaling the world about camera 0 moves camera c by rho = (s - 1) t_c, phi = 0: no cost change.
    scale_direction = np.concatenate([np.concatenate([T[:3, 3], np.zeros(3)]) for T in scene.poses])
    curvature = scale_direction @ information @ scale_direction / (scale_direction @ scale_direction)
    assert curvature < 1e-8 * np.linalg.eigvalsh(information)[-1]
    with pytest.raises(BundleInputError, match="singular"):
        relative_information(bundle_adjust(problem), 2, 4)
    # Two fixed poses fix the scale: the same direction is now stiff.
    two = problem_for(scene, scene.poses, scene.points, scene.clean, two_fixed(6))
    information = bundle_adjust(two).camera_information
    free = np.repeat(~two_fixed(6), 6)
    v = scale_direction[free]
    assert v @ information[np.ix_(free, free)] @ v / (v @ v) > 1e-4 * np.linalg.eigvalsh(information)[-1]


def test_rotation_only_window_stays_finite_and_says_it_has_no_baseline() -> None:
    """A drone yawing on the spot: depths are unobservable, rotations still refine, the information is singular."""
    rng = np.random.default_rng(14)
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, :3] = so3.exp(np.outer(0.05 * np.arange(5), [0.0, 1.0, 0.0]))
    world = np.concatenate([rng.uniform(-2, 2, (100, 2)), rng.uniform(4, 8, (100, 1))], 1)
    cam, point = (a.ravel() for a in np.meshgrid(np.arange(5), np.arange(100), indexing="ij"))
    p_cam, _ = camera_points(poses, world.T, cam, point)
    uv = np.stack([K[0, 0] * p_cam[0] / p_cam[2] + K[0, 2], K[1, 1] * p_cam[1] / p_cam[2] + K[1, 2]], 1)
    uv += 0.5 * rng.standard_normal(uv.shape)
    fixed = np.array([True, True, False, False, False])
    start = poses.copy()
    start[2:] = retract(poses[2:], 0.01 * rng.standard_normal((3, 6)))
    problem = BundleProblem(start, world * (1 + 0.05 * rng.standard_normal((100, 1))), cam, point, uv, K, fixed)
    result = bundle_adjust(problem)
    assert np.all(np.isfinite(result.cam_T_world)) and np.all(np.isfinite(result.camera_information))
    assert pose_errors(result.cam_T_world, poses)[1] < pose_errors(start, poses)[1] / 3
    with pytest.raises(BundleInputError, match="no baseline"):
        relative_information(result, 1, 2)


# --- robust kernel -------------------------------------------------------------------------------------------


def test_huber_kernel_keeps_gross_outliers_from_bending_the_window() -> None:
    rng = np.random.default_rng(6)
    scene = make_scene(rng)
    fixed = two_fixed(6)
    poses, points = perturbed(scene, rng, fixed, pose_sigma=0.02, point_sigma=0.02)
    pixels = scene.clean + 0.5 * rng.standard_normal(scene.clean.shape)
    outlier = rng.random(len(pixels)) < 0.15
    direction = rng.standard_normal((int(outlier.sum()), 2))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    corrupted = pixels.copy()
    corrupted[outlier] += rng.uniform(20, 50, (len(direction), 1)) * direction
    params = BundleParams(iterations=20)
    clean = bundle_adjust(problem_for(scene, poses, points, pixels, fixed, keep=~outlier), params)
    robust = bundle_adjust(problem_for(scene, poses, points, corrupted, fixed), params)
    plain = bundle_adjust(
        problem_for(scene, poses, points, corrupted, fixed), dataclasses.replace(params, huber_px=None)
    )
    clean_t, clean_r = pose_errors(clean.cam_T_world, scene.poses)
    robust_t, robust_r = pose_errors(robust.cam_T_world, scene.poses)
    plain_t, _ = pose_errors(plain.cam_T_world, scene.poses)
    # Huber bounds an outlier's pull without removing it: the window moves a little, far less than plain LS.
    assert robust_t < 3 * clean_t and robust_r < 3 * clean_r, (clean_t, robust_t, clean_r, robust_r)
    assert plain_t > 5 * robust_t, (plain_t, robust_t)
    bent = pose_errors(robust.cam_T_world, clean.cam_T_world)[0]
    assert bent < 0.25 * pose_errors(plain.cam_T_world, clean.cam_T_world)[0]
    median_point_error = [np.median(np.linalg.norm(r.points - scene.points, axis=1)) for r in (clean, robust, plain)]
    assert median_point_error[1] < 2 * median_point_error[0] < median_point_error[2] / 2, median_point_error
    # The kernel's inliers fit at the noise level; the outliers stand out by their residual.
    assert np.median(robust.residual_px[~outlier]) < 0.8  # 0.59 px for 2-D noise of 0.5 px
    assert np.median(robust.residual_px[outlier]) > 15


# --- Jacobians ----------------------------------------------------------------------------------------------


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = so3.exp(rng.uniform(-np.pi, np.pi) * rng.standard_normal(3) / 1.8)
    T[:3, 3] = rng.standard_normal(3)
    return T


def _pixels_of(pose: np.ndarray, point: np.ndarray, K_: np.ndarray) -> np.ndarray:
    p = pose[:3, :3] @ point + pose[:3, 3]
    return (K_ @ (p / p[2]))[:2]


@given(seed=seeds)
@settings(max_examples=30, deadline=None)
def test_pixel_jacobians_match_central_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose = _random_pose(rng)
    # A point 0.5-10 in front of the camera, anywhere in a 90 deg cone.
    p_cam = np.array([*rng.uniform(-1, 1, 2), 1.0]) * rng.uniform(0.5, 10)
    point = pose[:3, :3].T @ (p_cam - pose[:3, 3])
    K_ = np.array([[rng.uniform(200, 800), rng.uniform(-2, 2), 320], [0, rng.uniform(200, 800), 240], [0, 0, 1]])
    got, _ = camera_points(pose[None], point[:, None], np.zeros(1, int), np.zeros(1, int))
    J = pixel_jacobians(got, pose[:3, :3][:, :, None], K_)[:, :, 0]
    h = 1e-6
    numeric = np.zeros((2, 9))
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        numeric[:, i] = (_pixels_of(retract(pose, e), point, K_) - _pixels_of(retract(pose, -e), point, K_)) / (2 * h)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        numeric[:, 6 + i] = (_pixels_of(pose, point + e, K_) - _pixels_of(pose, point - e, K_)) / (2 * h)
    np.testing.assert_allclose(J, numeric, rtol=1e-5, atol=1e-5 * np.abs(numeric).max())


def test_assembled_gradient_matches_the_numerical_gradient_of_the_cost() -> None:
    """Whitening, IRLS weights, depth priors and the scatter into blocks, against d cost / d state."""
    rng = np.random.default_rng(7)
    scene = make_scene(rng, cams=4, points=30)
    fixed = np.array([True, False, False, False])
    poses, points = perturbed(scene, rng, fixed)
    pixels = scene.clean + 3.0 * rng.standard_normal(scene.clean.shape)  # some beyond the 2 px threshold
    prior = DepthPrior(np.array([1, 2, 3]), np.array([0, 1, 2]), np.array([4.0, 4.2, 3.9]), np.array([0.1, 0.2, 0.1]))
    problem = problem_for(scene, poses, points, pixels, fixed, prior)
    params = BundleParams(pixel_sigma_px=0.7, depth_huber_sigma=1.0)
    layout = ba._layout(problem, params)

    def cost(poses_, points_):
        r, _, _, valid = ba._residuals(layout, poses_, points_.T, K, params.min_depth)
        return ba._cost(layout, r, valid)

    lin = ba._linearise(layout, poses, points.T.copy(), K, params.min_depth)
    assert lin.cost == pytest.approx(cost(poses, points))
    h = 1e-6
    numeric_c = np.zeros((3, 6))
    for f, c in enumerate(np.flatnonzero(~fixed)):
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            plus, minus = poses.copy(), poses.copy()
            plus[c], minus[c] = retract(poses[c], e), retract(poses[c], -e)
            numeric_c[f, i] = (cost(plus, points) - cost(minus, points)) / (2 * h)
    numeric_p = np.zeros_like(points)
    for j in range(len(points)):
        for i in range(3):
            plus, minus = points.copy(), points.copy()
            plus[j, i] += h
            minus[j, i] -= h
            numeric_p[j, i] = (cost(poses, plus) - cost(poses, minus)) / (2 * h)
    np.testing.assert_allclose(lin.g_c.reshape(3, 6), numeric_c, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(lin.g_p, numeric_p, rtol=1e-5, atol=1e-4)


def test_schur_step_equals_the_dense_normal_equations_solve() -> None:
    """The reduced camera system and the point back-substitution give the full system's step."""
    rng = np.random.default_rng(13)
    scene = make_scene(rng, cams=4, points=40)
    fixed = np.array([True, False, False, True])
    poses, points = perturbed(scene, rng, fixed)
    prior = DepthPrior(np.array([1, 2]), np.array([0, 1]), np.array([4.0, 4.2]), np.array([0.1, 0.2]))
    problem = problem_for(scene, poses, points, scene.clean + rng.standard_normal(scene.clean.shape), fixed, prior)
    layout = ba._layout(problem, BundleParams())
    lin = ba._linearise(layout, poses, points.T.copy(), K, 1e-6)
    damping = 0.3
    d_c, d_p, predicted = ba._solve(lin, damping)
    n_c = len(lin.g_c)
    H = np.zeros((n_c + lin.g_p.size,) * 2)
    H[:n_c, :n_c] = ba._block_diag(lin.H_cc)
    H[:n_c, n_c:], H[n_c:, :n_c] = lin.H_pc.T, lin.H_pc
    for j, block in enumerate(lin.H_pp):
        H[n_c + 3 * j : n_c + 3 * j + 3, n_c + 3 * j : n_c + 3 * j + 3] = block
    D = np.clip(np.diag(H), 1e-6, 1e32)
    g = np.concatenate([lin.g_c, lin.g_p.ravel()])
    step = np.linalg.solve(H + damping * np.diag(D), -g)
    np.testing.assert_allclose(np.concatenate([d_c.ravel(), d_p.ravel()]), step, rtol=1e-7, atol=1e-9)
    assert predicted == pytest.approx(-(g @ step) - 0.5 * step @ H @ step, rel=1e-7)


# --- information -------------------------------------------------------------------------------------------


def _eigenvalues(a: np.ndarray) -> np.ndarray:
    return np.linalg.eigvalsh(0.5 * (a + a.T))


@given(seed=seeds)
@settings(max_examples=10, deadline=None)
def test_relative_information_is_symmetric_positive_semidefinite(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = make_scene(rng, cams=5, points=80)
    fixed = two_fixed(5)
    poses, points = perturbed(scene, rng, fixed, pose_sigma=0.02, point_sigma=0.02)
    pixels = scene.clean + 0.5 * rng.standard_normal(scene.clean.shape)
    result = bundle_adjust(problem_for(scene, poses, points, pixels, fixed))
    for a, b in [(1, 2), (0, 3), (3, 4), (2, 0)]:
        info = relative_information(result, a, b)
        assert info.shape == (6, 6) and np.all(np.isfinite(info))
        np.testing.assert_array_equal(info, info.T)
        assert _eigenvalues(info)[0] >= -1e-9 * _eigenvalues(info)[-1]


def test_relative_information_of_the_inverse_is_its_adjoint_transform() -> None:
    """a_T_b = (b_T_a)⁻¹ has ε' = -Ad(a_T_b) ε, so I' = Ad⁻ᵀ I Ad⁻¹: checks the tangent convention."""
    rng = np.random.default_rng(8)
    scene = make_scene(rng, cams=5, points=100)
    result = bundle_adjust(problem_for(scene, scene.poses, scene.points, scene.clean, two_fixed(5)))
    info_ab, info_ba = relative_information(result, 1, 3), relative_information(result, 3, 1)
    a_T_b = result.cam_T_world[1] @ np.linalg.inv(result.cam_T_world[3])
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = Ad[3:, 3:] = a_T_b[:3, :3]
    Ad[:3, 3:] = so3.hat(a_T_b[:3, 3]) @ a_T_b[:3, :3]
    Ad_inverse = np.linalg.inv(Ad)
    np.testing.assert_allclose(
        info_ba, Ad_inverse.T @ info_ab @ Ad_inverse, rtol=1e-6, atol=1e-6 * np.abs(info_ba).max()
    )


def test_relative_information_grows_with_more_observations() -> None:
    rng = np.random.default_rng(9)
    scene = make_scene(rng)
    fixed = two_fixed(6)
    all_obs = bundle_adjust(problem_for(scene, scene.poses, scene.points, scene.clean, fixed))
    keep = np.isin(scene.point_index, np.arange(150))  # half the points
    half = bundle_adjust(problem_for(scene, scene.poses, scene.points, scene.clean, fixed, keep=keep))
    for a, b in [(1, 2), (0, 2), (2, 5)]:
        more, fewer = relative_information(all_obs, a, b), relative_information(half, a, b)
        assert _eigenvalues(more - fewer)[0] >= -1e-8 * _eigenvalues(more)[-1]
        assert np.trace(more) > 1.5 * np.trace(fewer)


# --- exclusions and bad input -----------------------------------------------------------------------------


def test_points_behind_a_camera_are_excluded_and_reported() -> None:
    rng = np.random.default_rng(10)
    scene = make_scene(rng, cams=4, points=100)
    fixed = two_fixed(4)
    points = scene.points.copy()
    points[0] = [0.0, 0.0, -2.0]  # behind camera 0 (at the origin, looking down +z)
    problem = problem_for(scene, scene.poses, points, scene.clean, fixed)
    result = bundle_adjust(problem)
    behind = np.flatnonzero(result.behind_camera)
    assert len(behind) > 0 and np.all(scene.point_index[behind] == 0)
    assert np.all(np.isinf(result.residual_px[behind]))
    assert np.all(np.isfinite(result.cam_T_world)) and np.all(np.isfinite(result.points))
    others = scene.point_index != 0
    assert np.sqrt(np.mean(result.residual_px[others & ~result.behind_camera] ** 2)) < 1.0


def _valid_kwargs() -> dict:
    rng = np.random.default_rng(11)
    scene = make_scene(rng, cams=3, points=20)
    return dict(
        cam_T_world=scene.poses,
        points=scene.points,
        cam_index=scene.cam_index,
        point_index=scene.point_index,
        pixels=scene.clean,
        K=K,
        fixed=np.array([True, False, True]),
    )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda kw: kw.update(fixed=np.zeros(3, bool)), "no pose is fixed"),
        (lambda kw: kw.update(fixed=np.ones(2, bool)), "fixed has shape"),
        (lambda kw: kw.update(pixels=kw["pixels"][:-1]), "pixels has shape"),
        (lambda kw: kw.update(point_index=kw["point_index"][:-1]), "point_index has shape"),
        (lambda kw: kw.update(points=kw["points"][:, :2]), "points has shape"),
        (lambda kw: kw.update(cam_index=kw["cam_index"] + 3), "cam_index points outside"),
        (lambda kw: kw.update(point_index=kw["point_index"] - 1), "point_index points outside"),
        (lambda kw: kw.update(cam_index=kw["cam_index"].astype(float)), "integer indices"),
        (lambda kw: kw.update(cam_T_world=kw["cam_T_world"] * 2), "non-rigid"),
        (lambda kw: kw.update(K=np.eye(3) * -1), "pinhole"),
        (
            lambda kw: kw.update(pixels=np.where(np.arange(len(kw["pixels"]))[:, None] == 0, np.nan, kw["pixels"])),
            "NaN",
        ),
        (lambda kw: kw.update(depth_prior=DepthPrior([0], [0], [-1.0], [0.1])), "depth must be > 0"),
        (lambda kw: kw.update(depth_prior=DepthPrior([0], [99], [1.0], [0.1])), "depth_prior.point_index"),
    ],
)
def test_bad_problems_raise_one_clear_value_error(change, message: str) -> None:
    kwargs = _valid_kwargs()
    with pytest.raises(ValueError, match=message) as caught:
        change(kwargs)
        BundleProblem(**kwargs)
    assert "\n" not in str(caught.value) and isinstance(caught.value, BundleInputError)


@pytest.mark.parametrize(
    "kwargs", [{"iterations": -1}, {"huber_px": 0.0}, {"pixel_sigma_px": 0.0}, {"min_gain_ratio": 1.0}]
)
def test_bad_params_raise_a_value_error(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        BundleParams(**kwargs)


def test_relative_information_rejects_bad_camera_pairs() -> None:
    result = bundle_adjust(BundleProblem(**_valid_kwargs()))
    with pytest.raises(ValueError, match="both fixed"):
        relative_information(result, 0, 2)
    with pytest.raises(ValueError, match="distinct indices"):
        relative_information(result, 1, 1)
    with pytest.raises(ValueError, match="distinct indices"):
        relative_information(result, 1, 7)
