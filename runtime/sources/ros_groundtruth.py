"""`--groundtruth-topic`: a bag's reference trajectory for `vista-edge eval` and the live summary's ATE.

Takes `geometry_msgs/PoseStamped`, `nav_msgs/Odometry` or `tf2_msgs/TFMessage` (`/tf`; name the
frame as `/tf:CHILD` when the topic carries more than one child frame). Poses are stamped with
their header stamps; a stamp that repeats or goes back is dropped, as the trajectory must grow.
The result is a `vista_edge.trajectory.Trajectory` (pose of the tracked frame in its parent).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from runtime.sources.ros_images import stamp_ns
from runtime.sources.rosbag import describe, open_reader, topics
from vista_edge.errors import InputError
from vista_edge.geometry import se3
from vista_edge.trajectory import Trajectory

POSE = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
GROUNDTRUTH_TYPES = (POSE, ODOMETRY, TF)


def split_topic(text: str) -> tuple[str, str | None]:
    """`/tf:base_link` -> ('/tf', 'base_link'); a ROS topic name never holds ':'."""
    topic, _, child = text.partition(":")
    return topic, child or None


def check_groundtruth_topic(reader: Any, bag: Path, text: str) -> str:
    """The message type of the ground-truth topic; InputError (one line) when it is missing or of another type."""
    topic, _ = split_topic(text)
    infos = {t.name: t for t in topics(reader)}
    candidates = ", ".join(t.name for t in infos.values() if t.msgtype in GROUNDTRUTH_TYPES) or "none"
    if topic not in infos:
        raise InputError(f"--groundtruth-topic {topic}: not in {bag}; its pose topics: {candidates}")
    if infos[topic].msgtype not in GROUNDTRUTH_TYPES:
        raise InputError(
            f"--groundtruth-topic {topic} is {infos[topic].msgtype}: give a PoseStamped, Odometry or tf topic "
            f"(its pose topics: {candidates})"
        )
    return infos[topic].msgtype


def read_groundtruth(path: str | Path, text: str) -> Trajectory:
    """The trajectory on topic `text` of the bag at `path` (see the module docstring)."""
    bag = Path(path)
    topic, child = split_topic(text)
    reader = open_reader(bag, "--groundtruth-topic bag")
    try:
        msgtype = check_groundtruth_topic(reader, bag, text)
        connections = [c for c in reader.connections if c.topic == topic]
        rows: list[tuple[int, Any]] = []
        children: set[str] = set()
        try:
            for connection, _, raw in reader.messages(connections=connections):
                message = reader.deserialize(raw, connection.msgtype)
                if msgtype == TF:
                    for transform in message.transforms:
                        children.add(transform.child_frame_id)
                        rows.append((stamp_ns(transform), transform))
                else:
                    rows.append((stamp_ns(message), message))
        except Exception as err:  # a damaged bag: rosbags, lz4, sqlite and struct errors
            raise InputError(f"--groundtruth-topic {topic}: {bag} breaks off ({describe(err)}): damaged") from None
    finally:
        reader.close()
    if msgtype == TF:
        rows = _one_child(rows, children, topic, child)
    return _trajectory(rows, msgtype, topic, bag)


def _one_child(rows: list[tuple[int, Any]], children: set[str], topic: str, child: str | None) -> list:
    if child is None and len(children) == 1:
        child = next(iter(children))
    if child is None or child not in children:
        listed = ", ".join(sorted(children)) or "none"
        raise InputError(f"--groundtruth-topic {topic}: name the tracked frame, {topic}:CHILD (child frames: {listed})")
    return [(stamp, t) for stamp, t in rows if t.child_frame_id == child]


def _pose_parts(message: Any, msgtype: str) -> tuple[Any, Any]:
    """(position-like, orientation) of one message: Point/Vector3 and Quaternion."""
    if msgtype == TF:
        return message.transform.translation, message.transform.rotation
    pose = message.pose.pose if msgtype == ODOMETRY else message.pose
    return pose.position, pose.orientation


def _trajectory(rows: list[tuple[int, Any]], msgtype: str, topic: str, bag: Path) -> Trajectory:
    rows = sorted(rows, key=lambda row: row[0])
    kept = [row for k, row in enumerate(rows) if k == 0 or row[0] > rows[k - 1][0]]
    if len(kept) < 3:
        raise InputError(f"--groundtruth-topic {topic}: {len(kept)} poses in {bag}: an ATE needs at least 3")
    parts = [_pose_parts(message, msgtype) for _, message in kept]
    xyz = np.array([[p.x, p.y, p.z] for p, _ in parts], dtype=np.float64)
    quat_xyzw = np.array([[q.x, q.y, q.z, q.w] for _, q in parts], dtype=np.float64)
    if not np.all(np.isfinite(xyz)) or not np.all(np.linalg.norm(quat_xyzw, axis=1) > 0.5):
        raise InputError(f"--groundtruth-topic {topic}: a pose in {bag} is not finite or has a zero quaternion")
    poses = se3.from_rotation_translation(Rotation.from_quat(quat_xyzw).as_matrix(), xyz)
    return Trajectory(np.array([stamp for stamp, _ in kept], dtype=np.float64) * 1e-9, poses)
