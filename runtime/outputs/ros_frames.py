"""The ROS frames every ROS output uses (REP 103 axes, REP 105 names), and the conversions into them.

- `map`: the fixed world, x forward, y left, z up (FLU), origin at the body's start position,
  heading zero at start. Live runs level it from ATTITUDE or the IMU as the MAVLink stream does;
  a recorded run has no gravity, so its map is the first keyframe's body frame.
- `odom`: the same as `map` (identity transform): vista-edge has one estimate, whose loop
  closures are blended into the stream (see "Corrections and reset_counter"); it is published so
  tools that expect map -> odom -> base_link find the chain.
- `base_link`: the body, FLU. `camera_optical_frame`: the camera (x right, y down, z forward), fixed
  on `base_link` by `--camera-mount` and `--camera-lever-arm` (published once on `/tf_static`).

The flight-controller outputs work in FRD (`runtime.stream.sample`); FLU is FRD turned by pi
about x, so poses, velocities and covariances convert by the same rotation `FLU_R_FRD`.
"""

from __future__ import annotations

import numpy as np

from runtime.stream.frames import LocalFrame, Mounting
from vista_edge.geometry import se3, sim3

MAP = "map"
ODOM = "odom"
BASE = "base_link"
CAMERA = "camera_optical_frame"

FLU_R_FRD = np.diag([1.0, -1.0, -1.0])  # x forward stays, y right -> left, z down -> up
_FLU_T_FRD = np.diag([1.0, -1.0, -1.0, 1.0])


def flu_pose(local_T_body_frd: np.ndarray) -> np.ndarray:
    """A body pose in the local FRD frame -> `map_T_base_link` (both FLU)."""
    return _FLU_T_FRD @ local_T_body_frd @ _FLU_T_FRD


def flu_covariance(covariance_frd: np.ndarray) -> np.ndarray:
    """6x6 (x, y, z, roll, pitch, yaw) covariance in FRD -> the same in FLU (a rotation of both blocks)."""
    J = np.kron(np.eye(2), FLU_R_FRD)
    return J @ covariance_frd @ J.T


def base_T_camera(mounting: Mounting) -> np.ndarray:
    """The static `base_link -> camera_optical_frame` transform of the mount (lever arm in metres)."""
    return _FLU_T_FRD @ mounting.body_T_cam


class MapFrame:
    """SLAM world (Sim(3) poses, world units) -> `map`, given the run's `LocalFrame` and metric scale."""

    def __init__(self, local: LocalFrame, metric_scale: float) -> None:
        self.local = local
        self.scale = metric_scale
        self.map_T_world = _FLU_T_FRD @ local.local_T_world(metric_scale)  # applies to metric world points

    def base_pose(self, world_T_cam_sim3: np.ndarray) -> np.ndarray:
        """`map_T_base_link` of a camera whose Sim(3) pose is `world_T_cam_sim3` (its scale dropped)."""
        return flu_pose(self.local.local_T_body(sim3.split(world_T_cam_sim3)[0], self.scale))

    def points(self, points_world: np.ndarray) -> np.ndarray:
        """(M, 3) world points (world units) -> (M, 3) float32 in `map` (metres when the scale is metric)."""
        metric = np.asarray(points_world, dtype=np.float64) * self.scale
        return se3.act(self.map_T_world, metric).astype(np.float32)


def recorded_map(mounting: Mounting, world_T_cam0_sim3: np.ndarray) -> MapFrame:
    """The map of a recorded run: the first keyframe's body, unlevelled, SLAM units."""
    return MapFrame(LocalFrame(mounting, sim3.split(world_T_cam0_sim3)[0], np.eye(3)), 1.0)
