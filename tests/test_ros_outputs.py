"""The ROS outputs' parts without a run: frames, stamps, the queued writer, the live sink's topics."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

from runtime.outputs.ros2_bag import QueuedBag
from runtime.outputs.ros_frames import MapFrame, base_T_camera, flu_covariance, flu_pose
from runtime.outputs.ros_live import LiveRos, StampClock
from runtime.stream.frames import LocalFrame, parse_mounting
from runtime.stream.sample import PoseSample
from vista_edge.geometry.se3 import from_rotation_translation as rigid


def test_flu_is_frd_turned_about_x() -> None:
    """Forward stays forward; right becomes -left, down becomes -up; a yaw to the right is a negative yaw."""
    frd = rigid(Rotation.from_euler("z", 30, degrees=True).as_matrix(), np.array([1.0, 2.0, 3.0]))
    flu = flu_pose(frd)
    assert np.allclose(flu[:3, 3], [1.0, -2.0, -3.0])
    assert np.allclose(Rotation.from_matrix(flu[:3, :3]).as_euler("xyz", degrees=True), [0, 0, -30])
    covariance = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    covariance[0, 1] = covariance[1, 0] = 0.5
    turned = flu_covariance(covariance)
    assert np.allclose(np.diag(turned), np.diag(covariance)) and np.isclose(turned[0, 1], -0.5)


def test_the_map_frame_puts_points_and_poses_where_the_body_sees_them() -> None:
    """A point 2 m in front of the forward camera at the start is 2 m ahead of base_link in map (x forward)."""
    mounting = parse_mounting("forward", "0.1,0,0")
    world_T_cam0 = rigid(Rotation.from_euler("y", 40, degrees=True).as_matrix(), np.array([0.3, -0.2, 1.0]))
    frame = MapFrame(LocalFrame(mounting, world_T_cam0, np.eye(3)), 2.0)
    point = frame.points(((world_T_cam0 @ np.array([0.0, 0.0, 1.0, 1.0]))[:3])[None])[0]
    assert np.allclose(point, [2.0 + 0.1, 0.0, 0.0], atol=1e-6)  # 1 SLAM unit = 2 m ahead of the camera, lever arm
    assert np.allclose(frame.base_pose(world_T_cam0), np.eye(4), atol=1e-9)  # the map is the start body
    assert np.allclose(base_T_camera(mounting)[:3, 3], [0.1, 0.0, 0.0])


def test_stamps_are_the_recordings_where_known_else_the_wall_clock() -> None:
    clock = StampClock(wall_offset_ns=1_000)
    clock.learn(SimpleNamespace(timestamp_ns=50, source_ns=1_700_000_000_000_000_000))
    clock.learn(SimpleNamespace(timestamp_ns=60, source_ns=None))
    assert clock.ros_ns(50) == 1_700_000_000_000_000_000 and clock.ros_ns(60) == 1_060
    assert clock.latest_ns == 1_700_000_000_000_000_000


class SlowBag:
    """A bag whose writes wait for `go`: the queue in front of it must not block its caller."""

    def __init__(self) -> None:
        self.types: dict = {}
        self.go = threading.Event()
        self.written: list = []
        self.counts: dict = {}
        self.error = None
        self.closed = False

    def write(self, topic, stamp_ns, message) -> None:
        self.go.wait()
        self.written.append((topic, stamp_ns))

    def close(self) -> None:
        self.closed = True


def test_a_full_queue_drops_and_never_blocks_then_close_writes_the_rest() -> None:
    bag = SlowBag()
    queued = QueuedBag(bag, size=3)
    for k in range(10):
        queued.write("/t", k, None)  # returns at once although nothing is written yet
    assert queued.dropped >= 6
    bag.go.set()
    queued.close()
    assert bag.closed and len(bag.written) == 10 - queued.dropped and bag.written[0] == ("/t", 0)


class ListBag:
    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.types = get_typestore(Stores.ROS2_HUMBLE).types
        self.written: list = []
        self.closed = False

    def write(self, topic, stamp_ns, message) -> None:
        self.written.append((topic, stamp_ns, message))

    def close(self) -> None:
        self.closed = True


def sample(seq: int, quality: int = 80) -> PoseSample:
    return PoseSample(
        capture_ns=1_000 + seq,
        seq=seq,
        position_local=np.array([1.0, 2.0, 3.0]),
        quat_wxyz_local_body=np.array([1.0, 0.0, 0.0, 0.0]),
        velocity_body=np.array([0.5, 0.1, 0.0]),
        angular_velocity_body=np.zeros(3),
        pose_covariance=np.eye(6) * 0.01,
        velocity_covariance=np.eye(3) * 0.04,
        quality=quality,
        reset_counter=0,
        keyframe_id=0,
        tracked_points=100,
        inliers=80,
    )


def test_the_live_sink_sends_tracked_frames_and_keeps_clouds_until_the_map_is_known() -> None:
    bag = ListBag()
    ros = LiveRos(bag, parse_mounting("forward"), 4.2, StampClock(wall_offset_ns=0))
    depth = np.ones((224, 224), np.float32)
    conf = np.full((224, 224), 5.0, np.float32)
    anchor = SimpleNamespace(
        capture_ns=999,
        depth=depth,
        conf=conf,
        K=np.array([[200.0, 0, 112], [0, 200.0, 112], [0, 0, 1]]),
        world_T_cam=np.eye(4),
        grey=np.zeros((224, 224), np.uint8),
    )
    ros.snapshot(SimpleNamespace(anchor=anchor, detail=None))
    ros.submit(sample(1, quality=-1))
    ros.submit(sample(2))
    topics = [topic for topic, _, _ in bag.written]
    assert topics == ["/tf_static", "/vista/odometry", "/tf"]  # lost frame: nothing; no map yet: no cloud
    odometry = bag.written[1][2]
    assert [odometry.pose.pose.position.x, odometry.pose.pose.position.y, odometry.pose.pose.position.z] == [1, -2, -3]
    assert np.isclose(odometry.twist.twist.linear.y, -0.1) and odometry.twist.covariance[0] == 0.04
    ros.follow(lambda: (LocalFrame(ros.mounting, np.eye(4), np.eye(3)), 1.0))
    ros.submit(sample(3))
    cloud = next(message for topic, _, message in bag.written if topic == "/vista/keyframes/cloud")
    assert cloud.width == 112 * 112 and bag.written[-1][1] == 999  # every 2nd pixel; the anchor's stamp
    ros.close()
    assert bag.closed
