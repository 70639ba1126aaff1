"""Every streamed pose, appended to `live_poses.tum` / `live_poses.csv` as it goes.

Nothing is kept in memory (an hour at 30 Hz would be ~55 MB of records), and the files are
flushed once a second, so a `kill -9` or a power cut loses at most the last second of poses.
`live_poses.tum` holds tracked poses only (lost frames have no pose), stamped with the
recording's own clock when a recording is replayed, so `vista-edge eval` can compare it with
the recording's ground truth; `live_poses.csv` holds every frame with its capture clock,
quality (-1 = lost) and reset_counter.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import TextIO

from runtime.outputs.sample import PoseSample
from vista_edge.errors import OutputError

FLUSH_EVERY_S = 1.0
TUM_HEADER = "# timestamp_s x y z qx qy qz qw  (body in the levelled local FRD frame, metres)"
CSV_HEADER = "seq,capture_s,source_s,x,y,z,qw,qx,qy,qz,quality,reset_counter"


class PoseLog:
    """Appends one line per sample to both files; `close()` flushes and closes them."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        try:
            folder.mkdir(parents=True, exist_ok=True)
            self._tum: TextIO = (folder / "live_poses.tum").open("w", encoding="utf-8")
            self._csv: TextIO = (folder / "live_poses.csv").open("w", encoding="utf-8")
        except OSError as err:
            raise OutputError(
                f"cannot write live poses to {folder} ({err.strerror}): choose a writable -o DIR"
            ) from None
        self._tum.write(TUM_HEADER + "\n")
        self._csv.write(CSV_HEADER + "\n")
        self._flushed = time.monotonic()
        self.error: str | None = None  # a write that failed (disk full): the run goes on, the stream too

    def write(self, sample: PoseSample, source_ns: int) -> None:
        if self.error is not None:
            return
        w, x, y, z = sample.quat_wxyz_local_body
        px, py, pz = sample.position_local
        stamp = f"{source_ns * 1e-9:.9f}"
        pose = f"{px:.6f} {py:.6f} {pz:.6f}"
        try:
            if not sample.lost:
                self._tum.write(f"{stamp} {pose} {x:.8f} {y:.8f} {z:.8f} {w:.8f}\n")
            self._csv.write(
                f"{sample.seq},{sample.capture_ns * 1e-9:.9f},{stamp},{px:.6f},{py:.6f},{pz:.6f},"
                f"{w:.8f},{x:.8f},{y:.8f},{z:.8f},{sample.quality},{sample.reset_counter}\n"
            )
            if time.monotonic() - self._flushed >= FLUSH_EVERY_S:
                self._flush()
        except OSError as err:
            self.error = f"{err.strerror or err}"

    def _flush(self) -> None:
        for handle in (self._tum, self._csv):
            handle.flush()
        self._flushed = time.monotonic()

    def close(self) -> None:
        try:
            self._flush()
        except OSError as err:
            self.error = self.error or f"{err.strerror or err}"
        for handle in (self._tum, self._csv):
            with contextlib.suppress(OSError):
                handle.close()
