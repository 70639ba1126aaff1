"""Every streamed pose, appended to `live_poses.tum` / `live_poses.csv` as it goes.

Nothing is kept in memory beyond the lines not yet written (an hour at 30 Hz would be ~55 MB
of records): the frame loop only queues each line, and a writer thread appends the queued lines
and syncs both files to disk every `FLUSH_EVERY_S`, so the frame loop never waits for the disk
and a `kill -9` or a power cut loses at most the last second of poses. Each file only ever holds whole lines: a write
that fails (disk full, file-size limit) is cut back to the last whole line, its lines stay
queued (up to `MAX_QUEUED_LINES`) and are tried again a second later and at `close()`.
`live_poses.tum` holds tracked poses only (lost frames have no pose), stamped with the
recording's own clock when a recording is replayed, so `vista-edge eval` can compare it with
the recording's ground truth; `live_poses.csv` holds every frame with its capture clock,
quality (-1 = lost) and reset_counter.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

from runtime.stream.sample import PoseSample
from vista_edge.errors import OutputError
from vista_edge.output_folder import describe_os_error, os_error_fix

FLUSH_EVERY_S = 0.5  # well inside the one-second guarantee, whatever the frame rate
MAX_QUEUED_LINES = 30 * 600  # per file, while the disk refuses: ten minutes at 30 Hz
FILE_MODE = 0o644
TUM_NAME, CSV_NAME = "live_poses.tum", "live_poses.csv"
TUM_HEADER = "# timestamp_s x y z qx qy qz qw  (body in the levelled local FRD frame, metres)"
CSV_HEADER = "seq,capture_s,source_s,x,y,z,qw,qx,qy,qz,quality,reset_counter"


class _AppendOnly:
    """One file of whole lines: appends a batch, or cuts a failed batch back off."""

    def __init__(self, path: Path, header: str) -> None:
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, FILE_MODE)
        self.size = 0
        self.queued: list[str] = []
        self.dropped = 0
        self.append([header + "\n"])

    def append(self, lines: list[str]) -> None:
        data = "".join(lines).encode("utf-8")
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self.fd, view) :]
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.size)
            raise
        self.size += len(data)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)


class PoseLog:
    """`write(sample)` queues a line for both files; a thread appends them; `close()` writes the rest."""

    def __init__(self, folder: Path, flush_every_s: float = FLUSH_EVERY_S) -> None:
        self.folder = folder
        try:
            folder.mkdir(parents=True, exist_ok=True)
            self._tum = _AppendOnly(folder / TUM_NAME, TUM_HEADER)
            self._csv = _AppendOnly(folder / CSV_NAME, CSV_HEADER)
        except OSError as err:
            raise OutputError(
                f"cannot write live poses to {folder} ({describe_os_error(err, folder)}): {os_error_fix(err, folder)}"
            ) from None
        self.error: str | None = None  # the newest failed write (disk full): the run and the stream go on
        self._lock = threading.Lock()  # the queues
        self._io = threading.Lock()  # one writer at a time
        self._closed = threading.Event()
        self._flush_every_s = flush_every_s
        self._thread = threading.Thread(target=self._run, name="live-pose-log", daemon=True)
        self._thread.start()

    def write(self, sample: PoseSample, source_ns: int) -> None:
        """Queue this frame's lines (no I/O here: the frame loop never waits for the disk)."""
        w, x, y, z = sample.quat_wxyz_local_body
        px, py, pz = sample.position_local
        stamp = f"{source_ns * 1e-9:.9f}"
        csv = (
            f"{sample.seq},{sample.capture_ns * 1e-9:.9f},{stamp},{px:.6f},{py:.6f},{pz:.6f},"
            f"{w:.8f},{x:.8f},{y:.8f},{z:.8f},{sample.quality},{sample.reset_counter}\n"
        )
        with self._lock:
            if not sample.lost:
                self._queue(self._tum, f"{stamp} {px:.6f} {py:.6f} {pz:.6f} {x:.8f} {y:.8f} {z:.8f} {w:.8f}\n")
            self._queue(self._csv, csv)

    @staticmethod
    def _queue(target: _AppendOnly, line: str) -> None:
        if len(target.queued) < MAX_QUEUED_LINES:
            target.queued.append(line)
        else:
            target.dropped += 1  # the disk has refused for minutes: the file stays contiguous

    def flush(self) -> None:
        """Append what is queued to both files and sync them to disk."""
        with self._io:
            for target in (self._tum, self._csv):
                with self._lock:
                    lines, target.queued = target.queued, []
                if not lines:
                    continue
                try:
                    target.append(lines)
                    os.fsync(target.fd)
                except OSError as err:
                    with self._lock:
                        target.dropped += max(0, len(lines) - MAX_QUEUED_LINES)
                        target.queued[:0] = lines[:MAX_QUEUED_LINES]
                    self.error = (
                        f"could not write {target.path.name} in {self.folder} ({describe_os_error(err, self.folder)})"
                    )

    @property
    def lines_missing(self) -> int:
        """Lines not in the files (still queued after a failed write, or dropped)."""
        with self._lock:
            return sum(len(target.queued) + target.dropped for target in (self._tum, self._csv))

    def _run(self) -> None:
        while not self._closed.wait(self._flush_every_s):
            self.flush()

    def close(self) -> None:
        """Stop the writer thread, write the rest; `error` stays set only if lines are missing."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._thread.join()
        self.flush()
        if not self.lines_missing:
            self.error = None
        for target in (self._tum, self._csv):
            target.close()
