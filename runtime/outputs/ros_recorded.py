"""A recorded run's results as ROS messages, appended while it runs (`vista-edge --tum DIR --ros2-bag OUT`).

Per keyframe, once it has a node (keyframe 0 gets one from keyframe 1's pass): `nav_msgs/Odometry`
and `/tf` (map -> odom -> base_link) at its pose then, stamped with its frame's timestamp, and its
point cloud (best node's maps then, in `map`). After every pose-graph run (a keyframe step that
ran one, or merged a background one) and after the final PGO: a `PoseArray` of every keyframe's
optimised pose. At the end, the final map on
`/vista/map/cloud`: every keyframe's cloud with its final maps and pose, the output folder's
`pointcloud.ply` thinned the same way. `/tf_static` holds `base_link -> camera_optical_frame`.

A keyframe's covariance is the live stream's model (`runtime.stream.pose_stream.pose_covariance`)
applied to its dense pass: every confident pixel an inlier at 1 px, its median depth and mean
confidence. It ranks keyframes; it is not a calibrated uncertainty.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from runtime.outputs.keyframe_cloud import keyframe_cloud
from runtime.outputs.ros_frames import BASE, CAMERA, MAP, ODOM, MapFrame, base_T_camera, recorded_map
from runtime.outputs.ros_messages import (
    CLOUD_TOPIC,
    MAP_CLOUD_TOPIC,
    ODOMETRY_TOPIC,
    POSES_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    RosMessages,
)
from runtime.stream.frames import Mounting
from runtime.stream.pose_stream import StreamParams, pose_covariance
from runtime.tracking.anchor import TrackResult

ASSUMED_REPROJECTION_PX = 1.0


def keyframe_covariance(keyframe: Any, conf_thres: float) -> np.ndarray:
    """6x6 covariance of a keyframe's pose in SLAM units (see the module docstring)."""
    confident = (keyframe.conf > conf_thres) & np.isfinite(keyframe.depth) & (keyframe.depth > 0)
    count = int(np.count_nonzero(confident))
    depth = float(np.median(keyframe.depth[confident] * keyframe.scale)) if count else 1.0
    track = TrackResult(
        keyframe_id=keyframe.view_id,
        world_T_cam=keyframe.world_T_cam,
        tracked=count,
        inliers=max(count, 1),
        quality=100,
        reprojection_px=ASSUMED_REPROJECTION_PX,
        median_depth=depth,
        mean_conf=float(np.mean(keyframe.conf[confident])) if count else 1.0,
        focal_px=float(keyframe.K[0, 0]),
    )
    return pose_covariance(track, 1.0, StreamParams())


class RecordedRos:
    """`step(slam, result)` from the run's `on_step`, `finish(slam)` after the final PGO (module docstring).

    `bag` has `types` and `write(topic, stamp_ns, message)`; `stamps_ns` maps frame indices to the
    source's integer timestamps (exact where the keyframe's float seconds are not).
    """

    def __init__(self, bag: Any, mounting: Mounting, conf_thres: float, stamps_ns: Mapping[int, int]) -> None:
        self.bag = bag
        self.messages = RosMessages(bag.types)
        self.mounting = mounting
        self.conf_thres = conf_thres
        self.stamps_ns = stamps_ns
        self._slam: Any = None
        self._written = 0
        self._map: MapFrame | None = None
        self._last_ns = 0
        self._pgo_runs = 0

    def step(self, slam: Any, result: Any) -> None:
        if slam is not self._slam:  # a stride restart: a new pipeline from the first frame
            self._slam, self._written, self._map, self._pgo_runs = slam, 0, None, 0
        if result.is_keyframe:
            self._new_keyframes(slam)
        if result.is_keyframe or result.optimized:  # a recorded run's PGOs run in keyframe steps
            runs = slam.stats().pgo_runs
            if runs != self._pgo_runs:
                self._pgo_runs = runs
                self._poses(slam)

    def finish(self, slam: Any) -> None:
        """After the final PGO: remaining keyframes, the optimised poses and the final map."""
        if slam is not self._slam:
            self._slam, self._written, self._map, self._pgo_runs = slam, 0, None, 0
        self._new_keyframes(slam)
        if self._map is None:
            return
        self._poses(slam)
        clouds = [self._cloud(self._map, slam.keyframe(view)) for view in range(self._written)]
        xyz = np.concatenate([c[0] for c in clouds]) if clouds else np.zeros((0, 3), np.float32)
        rgb = np.concatenate([c[1] for c in clouds]) if clouds else np.zeros((0, 3), np.uint8)
        self.bag.write(MAP_CLOUD_TOPIC, self._last_ns, self.messages.cloud(self._last_ns, xyz, rgb))

    def _stamp(self, keyframe: Any) -> int:
        return self.stamps_ns.get(keyframe.frame_index, round(keyframe.timestamp * 1e9))

    def _new_keyframes(self, slam: Any) -> None:
        views = slam.graph.views
        while self._written < slam.keyframe_count and views[self._written].best_node >= 0:
            self._keyframe(slam.keyframe(self._written))
            self._written += 1

    def _keyframe(self, keyframe: Any) -> None:
        stamp = self._stamp(keyframe)
        self._last_ns = max(self._last_ns, stamp)
        if self._map is None:
            self._map = recorded_map(self.mounting, keyframe.world_T_cam_sim3)
            links = [(BASE, CAMERA, base_T_camera(self.mounting))]
            self.bag.write(TF_STATIC_TOPIC, stamp, self.messages.transforms(stamp, links))
        map_T_base = self._map.base_pose(keyframe.world_T_cam_sim3)
        covariance = keyframe_covariance(keyframe, self.conf_thres)  # isotropic: the same in every frame
        self.bag.write(ODOMETRY_TOPIC, stamp, self.messages.odometry(stamp, map_T_base, covariance))
        links = [(MAP, ODOM, np.eye(4)), (ODOM, BASE, map_T_base)]
        self.bag.write(TF_TOPIC, stamp, self.messages.transforms(stamp, links))
        xyz, rgb = self._cloud(self._map, keyframe)
        self.bag.write(CLOUD_TOPIC, stamp, self.messages.cloud(stamp, xyz, rgb))

    def _cloud(self, map_frame: MapFrame, keyframe: Any) -> tuple[np.ndarray, np.ndarray]:
        if keyframe.depth is None:
            return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
        world, rgb = keyframe_cloud(
            keyframe.depth, keyframe.conf, keyframe.K, keyframe.world_T_cam_sim3, keyframe.image_rgb, self.conf_thres
        )
        return map_frame.points(world), rgb

    def _poses(self, slam: Any) -> None:
        if self._map is None:
            return
        poses = [self._map.base_pose(slam.graph.best_pose(view)) for view in range(self._written)]
        self.bag.write(POSES_TOPIC, self._last_ns, self.messages.pose_array(self._last_ns, poses))
