"""A camera pose from 2D-3D matches: PnP + RANSAC, refined, with its inliers. Pure: no state."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vista_edge.geometry import se3


@dataclass(frozen=True)
class PnpParams:
    ransac_px: float = 2.5
    iterations: int = 80
    min_inliers: int = 12
    min_inlier_ratio: float = 0.25
    min_in_front: float = 0.9  # inliers that must lie in front of the camera


@dataclass(frozen=True)
class PnpSolution:
    """`cam_T_world` (rigid) and the inlier mask over the input matches; None when no pose was found."""

    cam_T_world: np.ndarray | None
    inliers: np.ndarray
    residual_px: np.ndarray  # (N,) every match's reprojection error under the pose (inf when lost)

    @property
    def found(self) -> bool:
        return self.cam_T_world is not None


def project(cam_T_world: np.ndarray, world: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths (N,) of world points in a camera."""
    cam = se3.act(cam_T_world, world)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([K[0, 0] * cam[:, 0] / z + K[0, 2], K[1, 1] * cam[:, 1] / z + K[1, 2]], axis=1)
    return uv, z


def solve_pnp(
    world: np.ndarray, uv: np.ndarray, K: np.ndarray, guess: np.ndarray | None, params: PnpParams = PnpParams()
) -> PnpSolution:
    """The pose of the camera that sees `world` (N, 3) at `uv` (N, 2); `guess` a cam_T_world prior."""
    n = len(world)
    lost = PnpSolution(None, np.zeros(n, bool), np.full(n, np.inf))
    if n < params.min_inliers:
        return lost
    world = np.ascontiguousarray(world, np.float64)
    uv = np.ascontiguousarray(uv, np.float64)
    use_guess = guess is not None
    rvec = cv2.Rodrigues(guess[:3, :3])[0] if use_guess else None
    tvec = guess[:3, 3].reshape(3, 1).copy() if use_guess else None
    ok, rvec, tvec, index = cv2.solvePnPRansac(
        world,
        uv,
        K,
        None,
        rvec=rvec,
        tvec=tvec,
        useExtrinsicGuess=use_guess,
        iterationsCount=params.iterations,
        reprojectionError=params.ransac_px,
        confidence=0.999,
        flags=cv2.SOLVEPNP_ITERATIVE if use_guess else cv2.SOLVEPNP_EPNP,
    )
    if not ok or index is None or len(index) < params.min_inliers:
        return lost
    index = index.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(world[index], uv[index], K, None, rvec, tvec)
    cam_T_world = se3.from_rotation_translation(cv2.Rodrigues(rvec)[0], tvec.ravel())
    if not np.all(np.isfinite(cam_T_world)):
        return lost
    projected, depth = project(cam_T_world, world, K)
    residual = np.linalg.norm(projected - uv, axis=1)
    residual[~(depth > 0)] = np.inf
    inliers = residual < params.ransac_px
    count = int(inliers.sum())
    if count < params.min_inliers or count < params.min_inlier_ratio * n:
        return lost
    if np.mean(depth[index] > 0) < params.min_in_front:
        return lost  # a mirror solution with the points behind the camera
    return PnpSolution(cam_T_world, inliers, residual)


def world_T_cam(solution: PnpSolution) -> np.ndarray:
    """The solution as a camera pose in the world (the stream's convention)."""
    return se3.inverse(solution.cam_T_world)
