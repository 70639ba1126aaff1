"""ROS 2 messages of vista-edge's results: Odometry, TF, PointCloud2 and PoseArray.

Built from message classes looked up by name (`types["nav_msgs/msg/Odometry"]`, keyword
arguments, NumPy arrays for fixed-size arrays): `rosbags`' typestore gives them for bags, and an
`rclpy` publisher can pass a mapping to its generated classes, which take the same keywords.
Topics and frames are the module constants (and `runtime.outputs.ros_frames`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from runtime.outputs.ros_frames import BASE, MAP, ODOM

ODOMETRY_TOPIC = "/vista/odometry"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
CLOUD_TOPIC = "/vista/keyframes/cloud"
POSES_TOPIC = "/vista/keyframes/poses"
MAP_CLOUD_TOPIC = "/vista/map/cloud"
TOPIC_TYPES = {
    ODOMETRY_TOPIC: "nav_msgs/msg/Odometry",
    TF_TOPIC: "tf2_msgs/msg/TFMessage",
    TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    CLOUD_TOPIC: "sensor_msgs/msg/PointCloud2",
    POSES_TOPIC: "geometry_msgs/msg/PoseArray",
    MAP_CLOUD_TOPIC: "sensor_msgs/msg/PointCloud2",
}
NOT_ESTIMATED = -1.0  # first covariance element of a quantity not estimated (the sensor_msgs convention)
FLOAT32 = 7  # sensor_msgs/PointField datatype
POINT_STEP = 16  # x, y, z float32 and rgb packed into a float32 (the RViz / Foxglove convention)


class RosMessages:
    """Message builders over one mapping of message classes (see the module docstring)."""

    def __init__(self, types: Mapping[str, Any]) -> None:
        self.types = types

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](
            sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)
        )
        return self.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def pose(self, T: np.ndarray) -> Any:
        x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
        types = self.types
        return types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            orientation=types["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w)),
        )

    def vector(self, xyz: np.ndarray) -> Any:
        return self.types["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))

    def odometry(
        self,
        stamp_ns: int,
        odom_T_base: np.ndarray,
        pose_covariance: np.ndarray,
        twist: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> Any:
        """`base_link` in `odom`; `twist` = (linear m/s, angular rad/s, 6x6 covariance) in `base_link`,
        or None (not estimated: zeros, covariance[0] = -1)."""
        types = self.types
        if twist is None:
            linear = angular = np.zeros(3)
            twist_cov = np.zeros(36)
            twist_cov[0] = NOT_ESTIMATED
        else:
            linear, angular, cov = twist
            twist_cov = np.asarray(cov, dtype=np.float64).reshape(36)
        return types["nav_msgs/msg/Odometry"](
            header=self.header(stamp_ns, ODOM),
            child_frame_id=BASE,
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(odom_T_base), covariance=np.asarray(pose_covariance, dtype=np.float64).reshape(36)
            ),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types["geometry_msgs/msg/Twist"](linear=self.vector(linear), angular=self.vector(angular)),
                covariance=twist_cov,
            ),
        )

    def transforms(self, stamp_ns: int, links: Sequence[tuple[str, str, np.ndarray]]) -> Any:
        """One TFMessage of (parent, child, parent_T_child) links."""
        types = self.types
        stamped = []
        for parent, child, T in links:
            pose = self.pose(T)
            transform = types["geometry_msgs/msg/Transform"](
                translation=self.vector(T[:3, 3]), rotation=pose.orientation
            )
            stamped.append(
                types["geometry_msgs/msg/TransformStamped"](
                    header=self.header(stamp_ns, parent), child_frame_id=child, transform=transform
                )
            )
        return types["tf2_msgs/msg/TFMessage"](transforms=stamped)

    def cloud(self, stamp_ns: int, xyz: np.ndarray, rgb: np.ndarray) -> Any:
        """(M, 3) float32 points in `map` with (M, 3) uint8 colours, one unordered row."""
        table = np.empty((len(xyz), 4), dtype=np.float32)
        table[:, :3] = xyz
        rgb = np.asarray(rgb, dtype=np.uint32)
        table[:, 3] = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
        field = self.types["sensor_msgs/msg/PointField"]
        fields = [field(name=n, offset=4 * k, datatype=FLOAT32, count=1) for k, n in enumerate(("x", "y", "z", "rgb"))]
        return self.types["sensor_msgs/msg/PointCloud2"](
            header=self.header(stamp_ns, MAP),
            height=1,
            width=len(xyz),
            fields=fields,
            is_bigendian=False,
            point_step=POINT_STEP,
            row_step=POINT_STEP * len(xyz),
            data=table.reshape(-1).view(np.uint8),
            is_dense=True,
        )

    def pose_array(self, stamp_ns: int, map_T_bases: Sequence[np.ndarray]) -> Any:
        return self.types["geometry_msgs/msg/PoseArray"](
            header=self.header(stamp_ns, MAP), poses=[self.pose(T) for T in map_T_bases]
        )
