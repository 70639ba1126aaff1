"""Real bags made with `rosbags` from a TUM folder: ROS 1, ROS 2 sqlite3 and ROS 2 MCAP, raw or compressed.

Raw images are the decoded JPEG frames as `rgb8` (or another encoding); compressed ones carry the
sample's JPEG bytes unchanged, so both decode to exactly the pixels a `--tum` run reads. Header
stamps are the listing's timestamps in nanoseconds. `groundtruth` adds the folder's
groundtruth.txt as `geometry_msgs/PoseStamped` on GROUNDTRUTH_TOPIC.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

IMAGE_TOPIC = "/camera/image_raw"
COMPRESSED_TOPIC = "/camera/image_raw/compressed"
GROUNDTRUTH_TOPIC = "/groundtruth/pose"
KINDS = ("ros1", "sqlite3", "mcap")


def listing(folder: Path) -> list[tuple[int, Path]]:
    """(stamp ns, image path) of a TUM folder's rgb.txt."""
    rows = []
    for line in (folder / "rgb.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            stamp, name = line.split()
            rows.append((round(float(stamp) * 1e9), folder / name))
    return rows


def groundtruth(folder: Path) -> list[tuple[int, list[float]]]:
    rows = []
    for line in (folder / "groundtruth.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            values = [float(v) for v in line.split()]
            rows.append((round(values[0] * 1e9), values[1:]))
    return rows


class BagWriter:
    """One bag of `kind` at `path`: `add(topic, msgtype)`, `write(topic, log_ns, message)`, `close()`."""

    def __init__(self, path: Path, kind: str) -> None:
        self.kind = kind
        self.store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
        if kind == "ros1":
            self.writer: Any = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.connections: dict[str, Any] = {}

    def types(self) -> Any:
        return self.store.types

    def add(self, topic: str, msgtype: str) -> None:
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)

    def write(self, topic: str, log_ns: int, message: Any) -> None:
        connection = self.connections[topic]
        serialize = self.store.serialize_ros1 if self.kind == "ros1" else self.store.serialize_cdr
        self.writer.write(connection, log_ns, serialize(message, connection.msgtype))

    def header(self, stamp: int, frame_id: str) -> Any:
        types = self.store.types
        time = types["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        if self.kind == "ros1":
            return types["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def close(self) -> None:
        self.writer.close()


def image_message(bag: BagWriter, stamp: int, rgb: np.ndarray, encoding: str = "rgb8") -> Any:
    """A sensor_msgs/Image of `rgb` in `encoding` (rgb8, bgr8, mono8 or a bayer_* pattern)."""
    pixels = encode(rgb, encoding)
    height, width = pixels.shape[:2]
    step = pixels.strides[0] if pixels.ndim == 3 else width
    Image = bag.types()["sensor_msgs/msg/Image"]
    return Image(
        header=bag.header(stamp, "camera"),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=step,
        data=np.ascontiguousarray(pixels).reshape(-1),
    )


def encode(rgb: np.ndarray, encoding: str) -> np.ndarray:
    if encoding == "rgb8":
        return rgb
    if encoding == "bgr8":
        return np.ascontiguousarray(rgb[:, :, ::-1])
    if encoding == "mono8":
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    pattern = encoding.removeprefix("bayer_").removesuffix("8")  # e.g. rggb: the 2x2 block, row by row
    mosaic = np.empty(rgb.shape[:2], np.uint8)
    channel = {"r": 0, "g": 1, "b": 2}
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        mosaic[dy::2, dx::2] = rgb[dy::2, dx::2, channel[pattern[k]]]
    return mosaic


def write_bag(
    path: Path,
    folder: Path,
    kind: str,
    *,
    compressed: bool = False,
    with_groundtruth: bool = False,
    encoding: str = "rgb8",
    frames: Callable[[list], list] = lambda rows: rows,
) -> Path:
    """A bag at `path` holding `folder`'s frames (see the module docstring); returns the path to pass."""
    target = path.with_suffix(".bag") if kind == "ros1" else path
    bag = BagWriter(target, kind)
    topic = COMPRESSED_TOPIC if compressed else IMAGE_TOPIC
    bag.add(topic, "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image")
    messages = []
    for stamp, image in frames(listing(folder)):
        if compressed:
            data = np.frombuffer(image.read_bytes(), np.uint8)
            message = bag.types()["sensor_msgs/msg/CompressedImage"](
                header=bag.header(stamp, "camera"), format="jpeg", data=data
            )
        else:
            rgb = cv2.cvtColor(cv2.imread(str(image), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            message = image_message(bag, stamp, rgb, encoding)
        messages.append((stamp, topic, message))
    if with_groundtruth:
        bag.add(GROUNDTRUTH_TOPIC, "geometry_msgs/msg/PoseStamped")
        types = bag.types()
        for stamp, (tx, ty, tz, qx, qy, qz, qw) in groundtruth(folder):
            pose = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=tx, y=ty, z=tz),
                orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            )
            message = types["geometry_msgs/msg/PoseStamped"](header=bag.header(stamp, "world"), pose=pose)
            messages.append((stamp, GROUNDTRUTH_TOPIC, message))
    for stamp, name, message in sorted(messages, key=lambda item: item[0]):
        bag.write(name, stamp, message)
    bag.close()
    return target
