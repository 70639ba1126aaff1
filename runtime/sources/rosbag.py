"""`--rosbag PATH --image-topic TOPIC`: frames of a ROS 1 `.bag` or a ROS 2 bag folder (sqlite3 or MCAP).

Read with `rosbags` (pure Python, the `ros` extra), no ROS install. Each frame's timestamp is its
message's header stamp. Everything that can be checked without decoding the whole bag is checked
when the source opens, before the model loads: the path, the bag's index, the topic and its type,
that it has messages, and the first image's encoding. A bag that breaks later (truncated, a
malformed image) ends the frames there: `error` then holds the one-line InputError the run raises
after writing what it computed. A frame whose stamp does not grow is skipped and counted.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.sources.base import Frame
from runtime.sources.ros_images import IMAGE_TYPES, ImageDecodeError, check_encoding, stamp_ns, to_rgb
from vista_edge.errors import InputError


def _rosbags() -> Any:
    try:
        from rosbags import highlevel
    except ImportError:
        raise InputError("reading rosbags needs the ros extra: pip install 'vista-edge[ros]'") from None
    return highlevel


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: its message type and message count."""

    name: str
    msgtype: str
    count: int

    @property
    def is_image(self) -> bool:
        return self.msgtype in IMAGE_TYPES


def bag_path(path: str | Path, option: str = "--rosbag") -> Path:
    """The bag's path; InputError (one line) when nothing is there (checked before the output folder)."""
    bag = Path(path)
    if not bag.exists():
        raise InputError(f"{option} {bag}: no such file or folder: give a ROS 1 .bag file or a ROS 2 bag folder")
    return bag


def open_reader(path: str | Path, option: str = "--rosbag") -> Any:
    """An opened `rosbags.highlevel.AnyReader`; InputError (one line) for a missing, damaged or empty bag."""
    highlevel = _rosbags()
    bag = bag_path(path, option)
    if bag.is_file() and bag.suffix != ".bag":
        raise InputError(
            f"{option} {bag}: a ROS 2 bag is the folder holding metadata.yaml, a ROS 1 bag ends in .bag: give one"
        )
    try:
        reader = highlevel.AnyReader([bag])
        reader.open()
    except (highlevel.AnyReaderError, OSError, ValueError, KeyError) as err:
        raise InputError(
            f"{option} {bag}: cannot read the bag ({describe(err)}): it is damaged or truncated; copy it again "
            "(or repair it: rosbag reindex for ROS 1, mcap recover for MCAP)"
        ) from None
    if reader.message_count == 0:
        reader.close()
        raise InputError(f"{option} {bag}: the bag holds no messages: record the camera topic first")
    return reader


def describe(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:160]}" if text else type(err).__name__


def topics(reader: Any) -> list[TopicInfo]:
    """Every topic of an open reader, by name."""
    return [TopicInfo(name, info.msgtype or "?", info.msgcount) for name, info in sorted(reader.topics.items())]


def image_topics_line(infos: list[TopicInfo]) -> str:
    images = [f"{t.name} ({t.msgtype.split('/')[-1]}, {t.count})" for t in infos if t.is_image]
    return f"its image topics: {', '.join(images)}" if images else "it has no Image or CompressedImage topic"


def choose_topic(reader: Any, bag: Path, topic: str | None) -> TopicInfo:
    """The image topic: `topic`, or the bag's only image topic when none is given."""
    infos = topics(reader)
    if topic is None:
        images = [t for t in infos if t.is_image]
        if len(images) == 1:
            return images[0]
        raise InputError(f"--rosbag {bag}: give --image-topic: {image_topics_line(infos)}")
    found = [t for t in infos if t.name == topic]
    if not found:
        raise InputError(f"--image-topic {topic}: not in {bag}; {image_topics_line(infos)}")
    info = found[0]
    if not info.is_image:
        raise InputError(
            f"--image-topic {topic} is {info.msgtype}, not sensor_msgs/Image or CompressedImage; "
            f"{image_topics_line(infos)}"
        )
    if info.count == 0:
        raise InputError(f"--image-topic {topic}: no messages in {bag}: record the camera topic first")
    return info


class RosbagSource:
    """The frames of one image topic, in log order; re-iterable (a stride restart reads the bag again)."""

    def __init__(self, path: str | Path, topic: str | None = None) -> None:
        self.path = Path(path)
        reader = open_reader(self.path)
        try:
            self.topic = choose_topic(reader, self.path, topic)
            self.name = f"{self.path}:{self.topic.name}"
            first = next(iter(self._messages(reader)), None)
            if first is None:
                raise InputError(f"--image-topic {self.topic.name}: no message can be read from {self.path}")
            try:
                check_encoding(first[1], self.topic.msgtype)
            except ImageDecodeError as err:
                raise InputError(f"--rosbag {self.path} {self.topic.name}: {err}") from None
        finally:
            reader.close()
        self.error: InputError | None = None
        self.skipped_stamps = 0
        self._names: list[str] = []

    def _messages(self, reader: Any) -> Iterator[tuple[int, Any]]:
        """(log time ns, message) of the topic; read failures become `InputError`."""
        connections = [c for c in reader.connections if c.topic == self.topic.name]
        messages = reader.messages(connections=connections)
        while True:
            try:
                item = next(messages, None)
                if item is None:
                    return
                connection, log_ns, raw = item
                message = reader.deserialize(raw, connection.msgtype)
            except Exception as err:  # rosbags, lz4, sqlite and struct errors of a damaged bag
                raise InputError(
                    f"--rosbag {self.path}: the bag breaks off after {len(self._names)} frames of "
                    f"{self.topic.name} ({describe(err)}): it is truncated or damaged; what was read is kept"
                ) from None
            yield log_ns, message

    def __iter__(self) -> Iterator[Frame]:
        self.error, self.skipped_stamps, self._names = None, 0, []
        reader = open_reader(self.path)
        previous = None
        try:
            for _, message in self._messages(reader):
                stamp = stamp_ns(message)
                if previous is not None and stamp <= previous:
                    self.skipped_stamps += 1
                    continue
                try:
                    rgb = to_rgb(message, self.topic.msgtype)
                except ImageDecodeError as err:
                    where = f"{self.path} {self.topic.name} frame {len(self._names)}"
                    raise InputError(f"--rosbag {where}: {err}") from None
                previous = stamp
                self._names.append(f"{stamp // 1_000_000_000}.{stamp % 1_000_000_000:09d}")
                yield Frame(rgb=rgb, timestamp_ns=stamp, seq=len(self._names) - 1)
        except InputError as err:
            self.error = err  # raised by the run once what was computed is written
        finally:
            reader.close()

    def expected_frames(self) -> int | None:
        return self.topic.count

    def view_names(self) -> list[str]:
        """Each frame's header stamp, `sec.nanosec` (the names TUM folders give their image files)."""
        return list(self._names)

    def close(self) -> None:
        """Nothing is held open between iterations."""


def input_error(source: Any) -> InputError | None:
    """The error that ended a (possibly wrapped) source's frames early, None when it read to the end."""
    while source is not None:
        error = getattr(source, "error", None)
        if isinstance(error, InputError):
            return error
        source = getattr(source, "inner", None)
    return None


def open_rosbag(path: str | Path, image_topic: str | None, groundtruth_topic: str | None = None) -> RosbagSource:
    """`--rosbag`: the image source, with `--groundtruth-topic` checked against the same bag first."""
    if groundtruth_topic:
        from runtime.sources.ros_groundtruth import check_groundtruth_topic

        reader = open_reader(path)
        try:
            check_groundtruth_topic(reader, Path(path), groundtruth_topic)
        finally:
            reader.close()
    return RosbagSource(path, image_topic)
