"""Live passes checked against the tracker's odometry: a confidently wrong pass no longer bends the chain."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation
from test_slam_graph import ExactFrontend, frames

from vista_edge.pass_check import OdometryPose, PassCheck
from vista_edge.slam import SchedulingPolicy, Slam

WRONG = Rotation.from_euler("y", 30, degrees=True).as_matrix()


class OneWrongPass(ExactFrontend):
    """Exact passes, but the pass of frames (`i`, `j`) is turned 30 degrees with full confidence."""

    def __init__(self, count: int, i: int, j: int) -> None:
        super().__init__(count)
        self.wrong = (i, j)

    def associate(self, view_i, view_j, *, min_pose_conf=None):
        pair = super().associate(view_i, view_j, min_pose_conf=min_pose_conf)
        if (view_i.index, view_j.index) != self.wrong:
            return pair
        pose = pair.pose_ij.copy()
        pose[:3, :3] = WRONG @ pose[:3, :3]
        return dataclasses.replace(pair, pose_ij=pose)


def odometry(frontend: ExactFrontend, frame: int, session: int = 1) -> OdometryPose:
    return OdometryPose(session, np.linalg.inv(frontend.world_T_cam[frame]), 2.0)


def run(frontend: ExactFrontend, count: int, check: PassCheck | None, neighbours: int = 2) -> Slam:
    config = {"keyframe_detection": "stride", "stride": 1, "pgo": False, "loop_closure": False}
    slam = Slam(frontend, {**config, "neighbor_edge_num": neighbours}, SchedulingPolicy.live(), pass_check=check)
    for k, (rgb, stamp) in enumerate(frames(count)):
        if check is not None:
            check.frame(odometry(frontend, k))
        slam.step(rgb, stamp)
    slam.finish()
    return slam


def rotation_errors_deg(slam: Slam, frontend: ExactFrontend) -> np.ndarray:
    _, poses = slam.trajectory()
    truth = np.linalg.inv(frontend.world_T_cam[1]) @ frontend.world_T_cam[1 : len(poses) + 1]
    relative = np.einsum("nji,njk->nik", truth[:, :3, :3], poses[:, :3, :3])
    return np.degrees(Rotation.from_matrix(relative).magnitude())


def test_a_wrong_adjacent_pass_is_placed_by_the_odometry_not_by_the_network() -> None:
    unchecked = run(OneWrongPass(9, 5, 4), 9, None)
    assert rotation_errors_deg(unchecked, OneWrongPass(9, 5, 4))[4:].min() > 20  # the official rule: all bent
    check = PassCheck()
    frontend = OneWrongPass(9, 5, 4)
    slam = run(frontend, 9, check)
    assert check.replaced == 1 and check.contradicted == 1
    assert rotation_errors_deg(slam, frontend).max() < 0.1


def test_a_wrong_neighbour_pass_is_rejected_and_counted() -> None:
    check = PassCheck()
    frontend = OneWrongPass(9, 6, 4)
    slam = run(frontend, 9, check)
    assert check.contradicted == 1 and check.replaced == 0
    assert slam.stats().passes_rejected == 1
    assert rotation_errors_deg(slam, frontend).max() < 0.1


def test_the_check_judges_only_what_one_odometry_session_saw() -> None:
    check = PassCheck()
    frontend = ExactFrontend(4)
    for view, frame in ((0, 1), (1, 2)):
        check.frame(odometry(frontend, frame, session=view + 1))  # a restart between the two frames
        check.bind(view)
    wrong = np.eye(4)
    wrong[:3, :3] = WRONG
    assert check.judge(1, 0, wrong, np.full((4, 4), 2.0)).agrees  # nothing to compare with: the official rule
    check.frame(None)  # a frame the odometry lost
    check.bind(2)
    assert check.judge(2, 1, wrong, np.full((4, 4), 2.0)).agrees


def test_a_translation_the_odometry_contradicts_is_caught_where_the_baseline_has_a_direction() -> None:
    check = PassCheck()
    frontend = ExactFrontend(4)
    for view, frame in ((0, 0), (1, 2)):  # 0.2 m apart at 2 m depth: a baseline with a direction
        check.frame(odometry(frontend, frame))
        check.bind(view)
    pose = np.linalg.inv(frontend.world_T_cam[0]) @ frontend.world_T_cam[2]
    assert check.judge(1, 0, pose, np.full((4, 4), 2.0)).agrees
    backwards = pose.copy()
    backwards[:3, 3] *= -1
    verdict = check.judge(1, 0, backwards, np.full((4, 4), 2.0))
    assert not verdict.agrees and np.allclose(verdict.pose_ij[:3, 3], pose[:3, 3])  # depth 2 / odometry's 2
