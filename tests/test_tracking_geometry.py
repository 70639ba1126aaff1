"""The tracker's pure parts on synthetic views: image mapping, PnP, triangulation, two-view start, alignment."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from runtime.tracking.alignment import Alignment, AnchorSample, chordal_mean, depth_ratio
from runtime.tracking.camera import ViewMapping
from runtime.tracking.initialisation import two_view_start
from runtime.tracking.local_map import Keyframe, LocalMap
from runtime.tracking.pnp import project, solve_pnp
from runtime.tracking.triangulation import triangulate
from vista_edge.geometry.se3 import inverse as invert_rigid

K = np.array([[262.5, 0.0, 159.5], [0.0, 262.5, 119.5], [0.0, 0.0, 1.0]])


def pose(rotvec, t) -> np.ndarray:
    """cam_T_world from a rotation vector and translation."""
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = Rotation.from_rotvec(rotvec).as_matrix(), t
    return out


def scene_points(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(3, 7, n)])


def rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(a[:3, :3] @ b[:3, :3].T).magnitude()))


@settings(max_examples=20, deadline=None)
@given(width=st.integers(160, 1920), aspect=st.floats(0.5, 1.0), u=st.floats(0, 1), v=st.floats(0, 1))
def test_view_mapping_round_trips_and_carries_intrinsics(width: int, aspect: float, u: float, v: float) -> None:
    height = max(60, int(width * aspect))
    mapping = ViewMapping.for_camera(width, height)
    uv = np.array([[u * (mapping.width - 1), v * (mapping.height - 1)]])
    assert np.allclose(mapping.to_working(mapping.to_view(uv)), uv)
    K_view = np.array([[200.0, 0, 111.5], [0, 200.0, 111.5], [0, 0, 1]])
    point = np.array([[0.3, -0.2, 2.0]])
    in_view = project(np.eye(4), point, K_view)[0]
    in_working = project(np.eye(4), point, mapping.working_K(K_view))[0]
    assert np.allclose(mapping.to_view(in_working), in_view, atol=1e-9)
    assert mapping.width <= 640


def test_pnp_recovers_the_pose_through_outliers_and_says_when_it_cannot() -> None:
    rng = np.random.default_rng(1)
    world = scene_points(rng, 150)
    truth = pose([0.05, -0.2, 0.02], [0.3, -0.1, 0.4])
    uv = project(truth, world, K)[0] + rng.normal(0, 0.5, (150, 2))
    uv[:30] += rng.uniform(20, 60, (30, 2))  # 20 % gross outliers
    solution = solve_pnp(world, uv, K, None)
    assert solution.found and rotation_deg(solution.cam_T_world, truth) < 0.3
    assert np.linalg.norm(solution.cam_T_world[:3, 3] - truth[:3, 3]) < 0.03
    assert not solution.inliers[:30].any() and solution.inliers[30:].mean() > 0.9
    assert not solve_pnp(world[:8], uv[:8], K, None).found  # too few matches: no pose, never a guess


def test_triangulation_keeps_points_every_view_agrees_on_and_measures_parallax() -> None:
    rng = np.random.default_rng(2)
    world = scene_points(rng, 80)
    cams = np.stack([pose([0, 0.03 * k, 0], [-0.15 * k, 0, 0]) for k in range(4)])
    view = np.repeat(np.arange(4), 80)
    row = np.tile(np.arange(80), 4)
    uv = np.concatenate([project(c, world, K)[0] for c in cams]) + rng.normal(0, 0.3, (320, 2))
    uv[3 * 80 + 5] += 15.0  # one view of point 5 is wrong: the point is dropped
    result = triangulate(cams, K, row, view, uv, 80)
    good = result.good
    assert not good[5] and good.mean() > 0.9
    relative = np.linalg.norm(result.points[good] - world[good], axis=1) / world[good, 2]
    assert np.median(relative) < 0.03  # 0.3 px over a 0.45 m baseline at 3-7 m
    near = triangulate(cams[:2] * 0 + cams[:1], K, row[:160], view[:160], uv[:160], 80)
    assert not near.good.any()  # two views from one place: no parallax, no depth


def test_two_view_start_recovers_motion_up_to_scale_and_refuses_a_pure_rotation() -> None:
    rng = np.random.default_rng(3)
    world = scene_points(rng, 200)
    second = pose([0.0, 0.05, 0.0], [-0.4, 0.05, 0.0])
    a = project(np.eye(4), world, K)[0] + rng.normal(0, 0.3, (200, 2))
    b = project(second, world, K)[0] + rng.normal(0, 0.3, (200, 2))
    start = two_view_start(a, b, K)
    assert start is not None and rotation_deg(start.cam_T_world, second) < 0.5
    direction = start.cam_T_world[:3, 3] / np.linalg.norm(start.cam_T_world[:3, 3])
    assert direction @ (second[:3, 3] / np.linalg.norm(second[:3, 3])) > 0.99
    assert np.isclose(np.median(start.points[start.good, 2]), 1.0)  # its own unit: median depth 1
    turned = pose([0.0, 0.15, 0.0], [0.0, 0.0, 0.0])
    b_turned = project(turned, world, K)[0] + rng.normal(0, 0.3, (200, 2))
    assert two_view_start(a, b_turned, K) is None  # no baseline: no depth to start from


def test_depth_ratio_is_robust_and_refuses_depths_that_share_no_scale() -> None:
    rng = np.random.default_rng(4)
    vo = rng.uniform(1, 3, 100)
    world = 2.5 * vo * rng.normal(1, 0.02, 100)
    world[:15] = rng.uniform(0.1, 20, 15)  # a few wrong depths
    assert depth_ratio(world, vo) == pytest.approx(2.5, rel=0.03)
    assert depth_ratio(rng.uniform(0.1, 20, 100), vo) is None
    assert depth_ratio(world[:5], vo[:5]) is None


def test_chordal_mean_of_noisy_rotations_is_near_the_truth() -> None:
    rng = np.random.default_rng(5)
    truth = Rotation.from_rotvec([0.3, -0.2, 1.0])
    noisy = Rotation.from_rotvec(rng.normal(0, 0.02, (30, 3))) * truth
    mean = chordal_mean(noisy.as_matrix())
    assert np.degrees((Rotation.from_matrix(mean) * truth.inv()).magnitude()) < 1.0  # 30 samples of ~2 deg noise


def sim3(scale: float, rotvec, t) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = scale * Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = t
    return out


def test_alignment_recovers_a_known_similarity_and_follows_the_graph() -> None:
    world_T_vo = sim3(1.7, [0.1, 0.4, -0.2], [1.0, -2.0, 0.5])
    alignment = Alignment()
    for k in range(4):
        vo = pose([0.0, 0.2 * k, 0.0], [0.3 * k, 0.0, 0.1 * k])  # cam_T_world in odometry units
        world_T_cam = world_T_vo @ invert_rigid(vo)  # a keyframe pose in the world (pass scale 1.7)
        alignment.add(AnchorSample(k, 1, world_T_cam, vo, 1.7))
    assert np.allclose(alignment.world_T_vo, world_T_vo, atol=1e-9)
    shifted = {k: sim3(1.0, [0, 0, 0], [0.5, 0, 0]) @ s.world_T_cam for k, s in enumerate(alignment._samples)}
    assert alignment.move(shifted)
    assert np.allclose(alignment.world_T_vo[:3, 3], world_T_vo[:3, 3] + [0.5, 0, 0])
    assert not alignment.move(shifted)  # the same poses again: nothing moved
    alignment.add(AnchorSample(9, 2, np.eye(4), np.eye(4), 1.0))  # a new odometry session
    assert alignment.session() == 2 and np.allclose(alignment.world_T_vo, np.eye(4))


def test_local_map_is_replaced_not_patched() -> None:
    keyframe = Keyframe(0, 0, np.eye(4), np.array([3, 1, 2]), np.zeros((3, 2)))
    local = LocalMap.start((keyframe,), np.array([3, 1]), np.array([[3.0, 0, 1], [1.0, 0, 1]]))
    grown = local.with_points(np.array([2, 3]), np.array([[2.0, 0, 1], [9.0, 0, 1]]), np.array([True, False]))
    assert list(local.point_ids) == [1, 3] and local.points[1, 0] == 3.0  # the old map is untouched
    has, row = grown.lookup(np.array([1, 2, 3, 7]))
    assert list(has) == [True, True, True, False]
    assert list(grown.points[row[has], 0]) == [1.0, 2.0, 9.0] and list(grown.weak[row[has]]) == [False, True, False]
    assert list(grown.keep_points(grown.point_ids != 2).point_ids) == [1, 3]
