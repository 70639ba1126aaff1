"""Recorded input: an image glob, a video file, a TUM RGB-D folder or a EuRoC MAV folder.

Each reader is a `FrameSource` yielding RGB uint8 frames with the recording's own
timestamps. Paths are checked when the source is opened, so a typo fails before the model
loads. A bad image file — empty, undecodable, truncated (a JPEG without its end marker, a PNG
without its IEND chunk) or too small for the network's crop — is a bad frame, not a lost
flight: it is skipped with one warning naming the file and counted (`bad_frames`). More than
`MAX_BAD_SHARE` of the listed frames bad ends the frames as a stop does (`failure` says why):
the run writes what it computed, then reports it as one error line.
"""

from __future__ import annotations

import glob
import logging
import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from runtime.sources.base import Frame
from vista_edge.errors import InputError
from vista_edge.preprocess import EDGE_TRIM

# Timestamps of image sequences without a clock: frame k at k / 30 s.
DEFAULT_FPS = 30.0
MAX_BAD_SHARE = 0.1  # more bad frames than this share of the listed ones ends the run (exit 2)
SHOWN_BAD_FILES = 20  # the summaries name this many bad files (all are counted)
JPEG_START, JPEG_SCAN, JPEG_END = b"\xff\xd8", b"\xff\xda", b"\xff\xd9"
PNG_START, PNG_END = b"\x89PNG", b"IEND"
log = logging.getLogger(__name__)


class BadFrameError(Exception):
    """An image file that is no usable frame; the message says why."""


def read_rgb(path: Path) -> np.ndarray:
    """Any 8-bit image file -> (H, W, 3) RGB uint8 (grey images replicated to 3 channels), or BadFrameError.

    libjpeg decodes a truncated JPEG with a grey bottom and only a stderr note naming no file,
    so the end markers are checked first: in a JPEG nothing may follow the last scan but its
    EOI marker (entropy-coded data cannot hold 0xFFD9), a PNG ends with its IEND chunk.
    """
    try:
        data = path.read_bytes()
    except OSError as err:
        raise BadFrameError(f"cannot read it ({err.strerror or err})") from None
    if not data:
        raise BadFrameError("empty file")
    if data.startswith(JPEG_START) and data.rfind(JPEG_END) <= data.rfind(JPEG_SCAN):
        raise BadFrameError("truncated JPEG (no end marker after its last scan)")
    if data.startswith(PNG_START) and PNG_END not in data[-16:]:
        raise BadFrameError("truncated PNG (no IEND chunk at its end)")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise BadFrameError("not a decodable image")
    height, width = bgr.shape[:2]
    if min(height, width) <= 2 * EDGE_TRIM:
        raise BadFrameError(f"{width}x{height} px is too small (the crop needs more than {2 * EDGE_TRIM} px per side)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


class ImageListSource:
    """Frames from a list of image files with one timestamp (integer nanoseconds) each."""

    def __init__(self, name: str, paths: list[Path], timestamps_ns: list[int]) -> None:
        if not paths:
            raise InputError(f"{name}: no images found: check the path or pattern")
        self.name = name
        self.paths = paths
        self.timestamps_ns = timestamps_ns
        self.bad: list[int] = []  # indices of skipped bad frames
        self.failure: str | None = None  # why the frames ended early (too many bad ones)

    def __iter__(self) -> Iterator[Frame]:
        allowed = int(MAX_BAD_SHARE * len(self.paths))
        for seq, (path, stamp) in enumerate(zip(self.paths, self.timestamps_ns, strict=True)):
            try:
                rgb = read_rgb(path)
            except BadFrameError as bad:
                self.bad.append(seq)
                log.warning(f"skipping bad frame {seq} ({path}): {bad}")
                if len(self.bad) > allowed:
                    first = self.paths[self.bad[0]]
                    self.failure = (
                        f"{len(self.bad)} of the first {seq + 1} frames of {self.name} are bad (more than "
                        f"{MAX_BAD_SHARE:.0%} of its {len(self.paths)}), first {first}: the run stopped there and "
                        "wrote what it had; check or re-copy the recording"
                    )
                    return
                continue
            yield Frame(rgb=rgb, timestamp_ns=stamp, seq=seq)

    @property
    def bad_frames(self) -> int:
        return len(self.bad)

    def bad_files(self) -> list[str]:
        """The first `SHOWN_BAD_FILES` bad files (for the summaries)."""
        return [str(self.paths[index]) for index in self.bad[:SHOWN_BAD_FILES]]

    def expected_frames(self) -> int | None:
        return len(self.paths)

    def view_names(self) -> list[str]:
        """The names of the frames that were yielded, in order (bad frames are not views)."""
        skipped = set(self.bad)
        return [path.name for index, path in enumerate(self.paths) if index not in skipped]

    def close(self) -> None:
        """Nothing is held open between frames."""


def bad_frame_summary(source: object) -> dict:
    """The summaries' count and first names of skipped bad frames (0 and [] for a source without)."""
    files = source.bad_files() if hasattr(source, "bad_files") else []
    return {"bad_frames": getattr(source, "bad_frames", 0), "bad_frame_files": files}


def image_paths(pattern: str) -> list[Path]:
    """The files `--images` names, sorted lexicographically as the official run.py; none is an InputError."""
    paths = [Path(p) for p in sorted(glob.glob(pattern)) if Path(p).is_file()]
    if not paths:
        raise InputError(f"--images {pattern!r} matches no files: quote the pattern and check the folder")
    return paths


def open_images(pattern: str) -> ImageListSource:
    """`--images "dir/*.png"`: the sorted glob; 30 Hz clock."""
    paths = image_paths(pattern)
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


def tum_listing(folder: str | Path) -> Path:
    """`rgb.txt` of a TUM RGB-D folder; an InputError when it is not there."""
    listing = Path(folder) / "rgb.txt"
    if not listing.is_file():
        raise InputError(f"--tum {folder}: no rgb.txt there: give a TUM RGB-D sequence folder")
    return listing


def open_tum(folder: str | Path) -> ImageListSource:
    """`--tum DIR`: TUM RGB-D layout, `rgb.txt` lines 'timestamp rgb/<file>' ('#' comments)."""
    root = Path(folder)
    listing = tum_listing(root)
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


def euroc_listing(folder: str | Path) -> Path:
    """`mav0/cam0/data.csv` (or `cam0/data.csv`) of a EuRoC MAV folder; an InputError when neither is there."""
    root = Path(folder)
    for cam in (root / "mav0" / "cam0", root / "cam0"):
        if (cam / "data.csv").is_file():
            return cam / "data.csv"
    raise InputError(f"--euroc {root}: no mav0/cam0/data.csv there: give a EuRoC MAV sequence folder")


def open_euroc(folder: str | Path) -> ImageListSource:
    """`--euroc DIR`: EuRoC MAV layout, `mav0/cam0/data.csv` lines 'timestamp_ns,filename'."""
    root = Path(folder)
    listing = euroc_listing(root)
    cam = listing.parent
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


def video_path(path: str | Path) -> Path:
    """`--video FILE` as a Path; an InputError when there is no such file."""
    if not Path(path).is_file():
        raise InputError(f"--video {path}: no such file")
    return Path(path)


class VideoSource:
    """Frames of a video file (OpenCV decoder), timestamps from the container's frame times."""

    def __init__(self, path: str | Path) -> None:
        self.path = video_path(path)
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
