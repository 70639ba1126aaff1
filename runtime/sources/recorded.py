"""Recorded input: an image glob, a video file, a TUM RGB-D folder or a EuRoC MAV folder.

Each reader is a `FrameSource` yielding RGB uint8 frames with the recording's own
timestamps. Paths are checked when the source is opened, so a typo fails before the model
loads; a frame that cannot be decoded fails with its file name.
"""

from __future__ import annotations

import glob
import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from runtime.sources.base import Frame
from vista_edge.errors import InputError

# Timestamps of image sequences without a clock: frame k at k / 30 s.
DEFAULT_FPS = 30.0


def _read_rgb(path: Path) -> np.ndarray:
    """Any 8-bit image file -> (H, W, 3) RGB uint8 (grey images replicated to 3 channels)."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"cannot decode image {path}: check that it is a readable PNG/JPEG file")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


class ImageListSource:
    """Frames from a list of image files with one timestamp (integer nanoseconds) each."""

    def __init__(self, name: str, paths: list[Path], timestamps_ns: list[int]) -> None:
        if not paths:
            raise InputError(f"{name}: no images found: check the path or pattern")
        self.name = name
        self.paths = paths
        self.timestamps_ns = timestamps_ns

    def __iter__(self) -> Iterator[Frame]:
        for seq, (path, stamp) in enumerate(zip(self.paths, self.timestamps_ns, strict=True)):
            yield Frame(rgb=_read_rgb(path), timestamp_ns=stamp, seq=seq)

    def expected_frames(self) -> int | None:
        return len(self.paths)

    def view_names(self) -> list[str]:
        return [path.name for path in self.paths]

    def close(self) -> None:
        """Nothing is held open between frames."""


def open_images(pattern: str) -> ImageListSource:
    """`--images "dir/*.png"`: glob, sorted lexicographically as the official run.py; 30 Hz clock."""
    paths = [Path(p) for p in sorted(glob.glob(pattern)) if Path(p).is_file()]
    if not paths:
        raise InputError(f"--images {pattern!r} matches no files: quote the pattern and check the folder")
    return ImageListSource(pattern, paths, [round(k / DEFAULT_FPS * 1e9) for k in range(len(paths))])


def read_listing(path: Path) -> list[str]:
    """The lines of a listing file (rgb.txt, data.csv); bytes that are not UTF-8 name their line."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8").splitlines()
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise InputError(f"{path}:{line}: not UTF-8 text: save the listing as UTF-8 (ASCII file names)") from None


def check_increasing(listing: Path, stamps: list[int], numbers: list[int]) -> None:
    """Timestamps must grow strictly: a duplicate or backwards one names its line."""
    for previous, stamp, number in zip(stamps, stamps[1:], numbers[1:], strict=False):
        if stamp <= previous:
            word = "repeats" if stamp == previous else "goes back from"
            raise InputError(
                f"{listing}:{number}: timestamp {word} the line before: sort the listing by time, one frame per stamp"
            )


def open_tum(folder: str | Path) -> ImageListSource:
    """`--tum DIR`: TUM RGB-D layout, `rgb.txt` lines 'timestamp rgb/<file>' ('#' comments)."""
    root = Path(folder)
    listing = root / "rgb.txt"
    if not listing.is_file():
        raise InputError(f"--tum {root}: no rgb.txt there: give a TUM RGB-D sequence folder")
    paths, stamps, numbers = [], [], []
    for number, line in enumerate(read_listing(listing), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) != 2:
            raise InputError(f"{listing}:{number}: expected 'timestamp filename', got {line.strip()!r}")
        try:
            seconds = float(fields[0])
        except ValueError:
            raise InputError(f"{listing}:{number}: timestamp {fields[0]!r} is not a number") from None
        if not math.isfinite(seconds):
            raise InputError(
                f"{listing}:{number}: timestamp {fields[0]!r} is not finite: give seconds, e.g. 1305031102.175"
            )
        stamps.append(round(seconds * 1e9))
        numbers.append(number)
        paths.append(root / fields[1])
    check_increasing(listing, stamps, numbers)
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise InputError(f"--tum {root}: {len(missing)} listed images are missing, first {missing[0]}")
    return ImageListSource(str(root), paths, stamps)


def open_euroc(folder: str | Path) -> ImageListSource:
    """`--euroc DIR`: EuRoC MAV layout, `mav0/cam0/data.csv` lines 'timestamp_ns,filename'."""
    root = Path(folder)
    cam = root / "mav0" / "cam0"
    if not (cam / "data.csv").is_file() and (root / "cam0" / "data.csv").is_file():
        cam = root / "cam0"
    listing = cam / "data.csv"
    if not listing.is_file():
        raise InputError(f"--euroc {root}: no mav0/cam0/data.csv there: give a EuRoC MAV sequence folder")
    paths, stamps, numbers = [], [], []
    for number, line in enumerate(read_listing(listing), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = [field.strip() for field in line.split(",")]
        if len(fields) != 2 or not fields[0].isdigit():
            raise InputError(f"{listing}:{number}: expected 'timestamp_ns,filename', got {line.strip()!r}")
        stamps.append(int(fields[0]))
        numbers.append(number)
        paths.append(cam / "data" / fields[1])
    check_increasing(listing, stamps, numbers)
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise InputError(f"--euroc {root}: {len(missing)} listed images are missing, first {missing[0]}")
    return ImageListSource(str(root), paths, stamps)


class VideoSource:
    """Frames of a video file (OpenCV decoder), timestamps from the container's frame times."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"--video {self.path}: no such file")
        self.name = str(self.path)
        probe = cv2.VideoCapture(str(self.path))
        opened = probe.isOpened()
        self._count = int(probe.get(cv2.CAP_PROP_FRAME_COUNT)) if opened else 0
        self._fps = probe.get(cv2.CAP_PROP_FPS) if opened else 0.0
        probe.release()
        if not opened:
            raise InputError(f"--video {self.path}: OpenCV cannot open it: convert it to H.264 MP4 or give --images")
        self._capture: cv2.VideoCapture | None = None

    def __iter__(self) -> Iterator[Frame]:
        self._capture = cv2.VideoCapture(str(self.path))
        fps = self._fps if self._fps > 0 else DEFAULT_FPS
        seq = 0
        try:
            while True:
                ok, bgr = self._capture.read()
                if not ok:
                    break
                yield Frame(rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), timestamp_ns=round(seq / fps * 1e9), seq=seq)
                seq += 1
        finally:
            self.close()
        if seq == 0:
            raise InputError(f"--video {self.path}: no frame could be decoded: check the codec")

    def expected_frames(self) -> int | None:
        return self._count if self._count > 0 else None

    def view_names(self) -> list[str]:
        return [f"frame_{k:06d}" for k in range(self._count)]

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None
