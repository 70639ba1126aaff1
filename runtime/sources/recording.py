"""A recording named as input: what kind it is and where, checked and opened by one pair of functions.

The recorded run, a live run that replays a recording at camera pace (`--realtime`) and the
live summary's accuracy (the recording's ground truth) all start from a `Recording`, built once
from the command line (`runtime.cli.inputs.recording_of`) or by a Python caller.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

RecordingKind = Literal["images", "video", "tum", "euroc", "rosbag"]
KINDS: tuple[RecordingKind, ...] = get_args(RecordingKind)  # in the order the options are read


@dataclass(frozen=True)
class Recording:
    """`--images GLOB`, `--video FILE`, `--tum DIR`, `--euroc DIR` or `--rosbag PATH` (with its topics)."""

    kind: RecordingKind
    path: str
    image_topic: str | None = None
    groundtruth_topic: str | None = None


def check_recording(recording: Recording) -> None:
    """The cheap check: the path exists and lists frames (InputError naming the fix); nothing is decoded."""
    from runtime.sources import recorded

    if recording.kind == "images":
        recorded.image_paths(recording.path)
    elif recording.kind == "video":
        recorded.video_path(recording.path)
    elif recording.kind == "tum":
        recorded.tum_listing(recording.path)
    elif recording.kind == "euroc":
        recorded.euroc_listing(recording.path)
    else:
        from runtime.sources.rosbag import bag_path

        bag_path(recording.path)


def open_recording(recording: Recording) -> Any:
    """The recording's `FrameSource`."""
    from runtime.sources import recorded

    if recording.kind == "images":
        return recorded.open_images(recording.path)
    if recording.kind == "video":
        return recorded.VideoSource(recording.path)
    if recording.kind == "tum":
        return recorded.open_tum(recording.path)
    if recording.kind == "euroc":
        return recorded.open_euroc(recording.path)
    from runtime.sources.rosbag import open_rosbag

    return open_rosbag(recording.path, recording.image_topic, recording.groundtruth_topic)


def groundtruth_of(recording: Recording | None) -> tuple[str, Callable[[], Any]] | None:
    """(label, reader) of the recording's ground truth — a TUM folder's `groundtruth.txt` or a bag's
    ground-truth topic — or None when it has none."""
    if recording is None:
        return None
    if recording.kind == "rosbag" and recording.groundtruth_topic:
        from runtime.sources.ros_groundtruth import read_groundtruth

        topic = recording.groundtruth_topic
        return f"{recording.path}:{topic}", lambda: read_groundtruth(recording.path, topic)
    if recording.kind == "tum":
        truth = Path(recording.path) / "groundtruth.txt"
        if truth.is_file():
            from vista_edge.formats.tum import read_tum

            return str(truth), lambda: read_tum(truth)
    return None
