"""`--ros2-bag OUT`: a ROS 2 bag (MCAP storage, `rosbags`) that Foxglove and `ros2 bag play` read as is.

`check_bag_target` runs before anything starts: OUT must not exist (an earlier bag is replaced
only with `--overwrite`; anything else there is never removed) and its folder must be writable.
`Ros2Bag` appends each message as it comes (MCAP chunks reach the file every MiB) and `close()`
writes the MCAP summary and `metadata.yaml`; the run closes it on every stop it survives
(end of input, SIGINT, SIGTERM, SIGHUP, errors). `QueuedBag` moves the serialising and writing
to a thread, so a live frame loop only enqueues: a full queue drops (counted), never blocks.
"""

from __future__ import annotations

import os
import queue
import shutil
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from runtime.outputs.ros_messages import TOPIC_TYPES
from vista_edge.errors import OutputError

QUEUE_SIZE = 2048


def _rosbags() -> tuple[Any, Any, Any]:
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise OutputError("--ros2-bag needs the ros extra: pip install 'vista-edge[ros]'") from None
    return Writer, StoragePlugin, get_typestore(Stores.ROS2_HUMBLE)


def is_bag_folder(path: Path) -> bool:
    return path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap")))


def check_bag_target(path: str | Path, *, overwrite: bool) -> Path:
    """OUT, ready to be created; OutputError (one line, with the fix) otherwise."""
    _rosbags()
    target = Path(path)
    if target.exists():
        if not (overwrite and is_bag_folder(target)):
            fix = "--overwrite replaces it" if is_bag_folder(target) else "it is not a bag: choose another path"
            raise OutputError(f"--ros2-bag {target} exists: {fix}")
        shutil.rmtree(target)
    parent = target.parent
    if not parent.is_dir():
        raise OutputError(f"--ros2-bag {target}: folder {parent} does not exist: create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"--ros2-bag {target}: folder {parent} is not writable: choose another path")
    return target


class Ros2Bag:
    """An open MCAP bag with vista-edge's topics; `write(topic, stamp_ns, message)` appends one message."""

    def __init__(self, path: str | Path, topics: Mapping[str, str] = TOPIC_TYPES) -> None:
        Writer, StoragePlugin, store = _rosbags()
        self.path = Path(path)
        self.types = store.types
        self._store = store
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
            self._connections = {
                topic: self._writer.add_connection(topic, msgtype, typestore=store) for topic, msgtype in topics.items()
            }
        except OSError as err:
            raise OutputError(f"--ros2-bag {self.path}: cannot create the bag ({err.strerror})") from None
        self.counts = dict.fromkeys(topics, 0)
        self.error: str | None = None
        self._closed = False

    def write(self, topic: str, stamp_ns: int, message: Any) -> None:
        """Append; after a write error (disk full) the bag takes nothing more and `error` says why."""
        if self.error is not None or self._closed:
            return
        connection = self._connections[topic]
        try:
            self._writer.write(connection, int(stamp_ns), self._store.serialize_cdr(message, connection.msgtype))
        except OSError as err:
            written = sum(self.counts.values())
            self.error = f"--ros2-bag {self.path}: write failed ({err.strerror}) after {written} messages"
            return
        self.counts[topic] += 1

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml (once)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        except OSError as err:
            self.error = self.error or f"--ros2-bag {self.path}: closing failed ({err.strerror})"


def bag_line(path: Path, counts: dict[str, int]) -> str:
    """The run's last line about the bag: messages in all, per topic."""
    topics = ", ".join(f"{count} {topic}" for topic, count in counts.items() if count)
    return f"ros2 bag: {sum(counts.values())} messages ({topics or 'none'}) -> {path}/"


class QueuedBag:
    """`Ros2Bag`'s interface with the work on a thread (see the module docstring)."""

    def __init__(self, bag: Ros2Bag, size: int = QUEUE_SIZE) -> None:
        self.bag = bag
        self.types = bag.types
        self.dropped = 0
        self._queue: queue.Queue[tuple[str, int, Any] | None] = queue.Queue(maxsize=size)
        self._thread = threading.Thread(target=self._run, name="ros2-bag-writer", daemon=True)
        self._thread.start()

    @property
    def counts(self) -> dict[str, int]:
        return self.bag.counts

    @property
    def error(self) -> str | None:
        return self.bag.error

    def write(self, topic: str, stamp_ns: int, message: Any) -> None:
        try:
            self._queue.put_nowait((topic, stamp_ns, message))
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            self.bag.write(*item)
        self.bag.close()

    def close(self) -> None:
        """Everything queued is written, then the bag is closed."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
