"""A live run's ROS output: a pose sink beside MAVLink and UDP JSON (`--ros2-bag OUT` with a camera or `--realtime`).

`LiveRos` takes what every sink takes, and nothing the frame loop does not already hand out:
- `submit(sample)` per frame (the `PoseSink` protocol): a tracked frame's `nav_msgs/Odometry`
  (odom -> base_link, covariance and twist from the sample, FRD turned into FLU) and `/tf`
  (map -> odom -> base_link); lost frames are not sent (Odometry cannot mark them).
- `subscribe(events)`: each `MapSnapshot` the frame loop folds in (as the live view does): every
  new anchor's point cloud (its first-node pointmap, thinned as the view does) and, whenever the
  pose graph moved the keyframes, a `PoseArray` of all of them.
  Frames offered to the keyframe process teach the stamp clock their recording's own time.
- `follow(frame_of)`: where the stream's map frame is (the loop's `LocalFrame` and metric scale)
  so that clouds and keyframe poses land in the odometry's frame; until it is known they wait.

`writer` is anything with `types` (message classes by name) and `write(topic, stamp_ns, message)`
— `runtime.outputs.ros2_bag.QueuedBag` here; an `rclpy` publisher with the same two members can
replace it without touching the pipeline.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

from runtime.outputs.keyframe_cloud import keyframe_cloud
from runtime.outputs.latency import LatencyRecorder
from runtime.outputs.ros_frames import (
    BASE,
    CAMERA,
    FLU_R_FRD,
    MAP,
    ODOM,
    MapFrame,
    base_T_camera,
    flu_covariance,
    flu_pose,
)
from runtime.outputs.ros_messages import (
    CLOUD_TOPIC,
    ODOMETRY_TOPIC,
    POSES_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    RosMessages,
)
from runtime.stream.frames import LocalFrame, Mounting
from runtime.stream.sample import PoseSample
from vista_edge.geometry import se3

ANGULAR_VELOCITY_VAR = 1.0  # (rad/s)^2: the stream does not estimate it; large enough not to be trusted
KNOWN_STAMPS = 4096  # capture -> recording stamps remembered (an anchor's frame is at most seconds old)

if TYPE_CHECKING:  # the frame loop's events: this sink only subscribes to them
    from runtime.live.events import LiveEvents


class StampClock:
    """Host-monotonic capture times -> ROS time: a replayed recording's own stamps, else the wall clock."""

    def __init__(self, wall_offset_ns: int | None = None) -> None:
        self.offset_ns = time.time_ns() - time.monotonic_ns() if wall_offset_ns is None else wall_offset_ns
        self._known: OrderedDict[int, int] = OrderedDict()
        self.latest_ns = 0

    def learn(self, frame: Any) -> None:
        if frame.source_ns is not None:
            self._known[frame.timestamp_ns] = frame.source_ns
            if len(self._known) > KNOWN_STAMPS:
                self._known.popitem(last=False)

    def ros_ns(self, capture_ns: int) -> int:
        stamp = self._known.get(capture_ns, capture_ns + self.offset_ns)
        self.latest_ns = max(self.latest_ns, stamp)
        return stamp


def sample_pose(sample: PoseSample) -> np.ndarray:
    """`local_T_body` (FRD) of a sample."""
    w, x, y, z = sample.quat_wxyz_local_body
    return se3.from_rotation_translation(
        Rotation.from_quat([x, y, z, w]).as_matrix(), np.asarray(sample.position_local, dtype=np.float64)
    )


class LiveRos:
    """See the module docstring."""

    label = "ros2_bag"

    def __init__(self, writer: Any, mounting: Mounting, conf_thres: float, clock: StampClock | None = None) -> None:
        self.writer = writer
        self.messages = RosMessages(writer.types)
        self.mounting = mounting
        self.conf_thres = conf_thres
        self.clock = clock or StampClock()
        self.latency = LatencyRecorder()
        self._frame_of: Callable[[], tuple[LocalFrame | None, float | None]] = lambda: (None, None)
        self._clouds: list[tuple[Any, np.ndarray]] = []  # anchors waiting for the map frame, with colours
        self._poses: dict[int, np.ndarray] | None = None  # the newest moved keyframe poses, waiting likewise
        self._static_sent = False
        self._closed = False

    def subscribe(self, events: LiveEvents) -> None:
        """Learn each offered frame's source stamp and take each keyframe snapshot of a live run."""
        events.on_offered(self.clock.learn)
        events.on_snapshot(self.snapshot)

    def follow(self, frame_of: Callable[[], tuple[LocalFrame | None, float | None]]) -> None:
        self._frame_of = frame_of

    def submit(self, sample: PoseSample) -> None:
        if sample.lost or self._closed:
            return
        stamp = self.clock.ros_ns(sample.capture_ns)
        if not self._static_sent:
            self._static_sent = True
            links = [(BASE, CAMERA, base_T_camera(self.mounting))]
            self.writer.write(TF_STATIC_TOPIC, stamp, self.messages.transforms(stamp, links))
        odom_T_base = flu_pose(sample_pose(sample))
        twist_cov = np.zeros((6, 6))
        twist_cov[:3, :3] = FLU_R_FRD @ sample.velocity_covariance @ FLU_R_FRD.T
        twist_cov[3:, 3:] = np.eye(3) * ANGULAR_VELOCITY_VAR
        twist = (FLU_R_FRD @ sample.velocity_body, FLU_R_FRD @ sample.angular_velocity_body, twist_cov)
        covariance = flu_covariance(sample.pose_covariance)
        self.writer.write(ODOMETRY_TOPIC, stamp, self.messages.odometry(stamp, odom_T_base, covariance, twist))
        links = [(MAP, ODOM, np.eye(4)), (ODOM, BASE, odom_T_base)]
        self.writer.write(TF_TOPIC, stamp, self.messages.transforms(stamp, links))
        self.latency.record(sample.capture_ns, time.monotonic_ns())
        self._flush()

    def snapshot(self, snapshot: Any) -> None:
        detail = snapshot.detail
        if snapshot.anchor is not None:
            image = detail.image_rgb if detail is not None and detail.image_rgb is not None else None
            self._clouds.append((snapshot.anchor, image if image is not None else snapshot.anchor.grey))
        if detail is not None and detail.world_T_keyframes is not None:
            self._poses = dict(detail.world_T_keyframes)

    def _map(self) -> MapFrame | None:
        local, scale = self._frame_of()
        return None if local is None or scale is None else MapFrame(local, scale)

    def _flush(self) -> None:
        """Clouds and keyframe poses that waited, once the stream's map frame exists."""
        if not self._clouds and self._poses is None:
            return
        map_frame = self._map()
        if map_frame is None:
            return
        for anchor, colors in self._clouds:
            stamp = self.clock.ros_ns(anchor.capture_ns)
            world, rgb = keyframe_cloud(
                anchor.depth, anchor.conf, anchor.K, anchor.world_T_cam, colors, self.conf_thres
            )
            self.writer.write(CLOUD_TOPIC, stamp, self.messages.cloud(stamp, map_frame.points(world), rgb))
        self._clouds = []
        if self._poses is not None:
            poses = [map_frame.base_pose(self._poses[k]) for k in sorted(self._poses)]
            stamp = self.clock.latest_ns
            self.writer.write(POSES_TOPIC, stamp, self.messages.pose_array(stamp, poses))
            self._poses = None

    def report(self) -> dict:
        """For `live_summary.json`: the bag, its messages per topic, what a full queue dropped, a write error."""
        writer = self.writer
        path = getattr(getattr(writer, "bag", None), "path", None)
        counts = dict(getattr(writer, "counts", {}))
        return {"path": str(path), "messages": counts, "dropped": getattr(writer, "dropped", 0), "error": writer.error}

    def close(self) -> None:
        """What waited is written if the map frame exists (else tracking never started), then the bag is closed."""
        if not self._closed:
            self._closed = True
            self._flush()
        self.writer.close()
