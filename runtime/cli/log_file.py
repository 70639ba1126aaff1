"""`--log-file PATH`: everything a run prints also goes to a file, each line timestamped (UTC).

On a robot nobody watches the terminal. The copy is taken at the file descriptors (1 and 2),
not at `sys.stderr`, so it also holds what the spawned keyframe process, onnxruntime and OpenCV
print. Each descriptor goes through a pipe whose reader thread writes the bytes on to the real
terminal unchanged and appends complete lines to the file. A line redrawn in place (`\\r`, the
progress line on a terminal) is logged once, as last drawn; off a terminal the progress line
prints every 100 frames anyway. The file is appended to (a restarted service keeps its history)
and closed after the entry point's last line (`vista_edge.entry.close_at_exit`), so an error
line or a crash's traceback is in it too.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import BinaryIO

from vista_edge import __version__
from vista_edge.entry import close_at_exit
from vista_edge.errors import OutputError
from vista_edge.program import PROGRAM

APPEND = os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC
JOIN_TIMEOUT_S = 5.0  # a keyframe process that outlives the run must not hold the exit
_ESCAPES = re.compile(rb"\x1b\[[0-9;]*[A-Za-z]")


def timestamp() -> str:
    """UTC, millisecond resolution: `2026-12-16T19:30:01.123Z`."""
    now = time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(now)) + f".{int(now % 1 * 1000):03d}Z"


class RunLog:
    """Tee descriptors 1 and 2 into `path` until `close()`."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: BinaryIO = os.fdopen(_above_stdio(os.open(self.path, APPEND, 0o644)), "ab")
        except OSError as err:
            raise OutputError(
                f"cannot open --log-file {self.path} ({err.strerror}): choose a writable file in an existing folder"
            ) from None
        self._lock = threading.Lock()
        self._saved: list[tuple[int, int]] = []  # (descriptor, its saved copy)
        self._readers: list[threading.Thread] = []

    def start(self, argv: list[str]) -> RunLog:
        self.write_line(f"{PROGRAM} {__version__} started (pid {os.getpid()}): {' '.join([PROGRAM, *argv])}")
        _flush_python_streams()
        for fd in (1, 2):
            try:
                saved = os.dup(fd)
            except OSError:  # not open (a daemon started with it closed): nothing to copy
                continue
            read_end, write_end = os.pipe()
            os.dup2(write_end, fd)
            os.close(write_end)
            self._saved.append((fd, saved))
            reader = threading.Thread(target=self._copy, args=(read_end, saved), name=f"log-file-{fd}", daemon=True)
            reader.start()
            self._readers.append(reader)
        return self

    def write_line(self, text: str) -> None:
        with self._lock:
            if not self._file.closed:  # a reader that outlived close() (a lingering child) writes nothing
                self._file.write(f"{timestamp()} {text}\n".encode())
                self._file.flush()

    def close(self) -> None:
        """Stop the copy (descriptors back as they were), log a crash's traceback, close the file."""
        crash = sys.exc_info()[1]
        if crash is not None and not isinstance(crash, SystemExit):
            for line in "".join(traceback.format_exception(crash)).rstrip().splitlines():
                self.write_line(line)  # the interpreter prints it to the terminal after us
        _flush_python_streams()
        for fd, saved in self._saved:
            os.dup2(saved, fd)  # closes the pipe's write end held at fd: its reader sees the end
        for reader in self._readers:
            reader.join(JOIN_TIMEOUT_S)
        for _, saved in self._saved:
            os.close(saved)
        self._saved.clear()
        with self._lock:
            self._file.close()

    def _copy(self, read_end: int, terminal: int) -> None:
        pending = b""
        while chunk := _read(read_end):
            with contextlib.suppress(OSError):  # a closed terminal must not stop the log
                _write_all(terminal, chunk)
            *lines, pending = (pending + chunk).split(b"\n")
            for line in lines:
                self._log_bytes(line)
            if b"\r" in pending:  # a line redrawn for hours keeps only its last drawing
                pending = pending[pending.rindex(b"\r") :]
        if pending:
            self._log_bytes(pending)
        os.close(read_end)

    def _log_bytes(self, line: bytes) -> None:
        shown = _ESCAPES.sub(b"", line.rsplit(b"\r", 1)[-1]).rstrip()
        if shown:
            self.write_line(shown.decode("utf-8", "replace"))


def _above_stdio(fd: int) -> int:
    """`fd` moved to 3 or above: a daemon started with descriptor 1 closed gets the log file there, and
    the tee would then replace the file by its own pipe and copy its lines into itself."""
    if fd > 2:
        return fd
    try:
        return fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 3)
    finally:
        os.close(fd)


def start_log_file(path: str | Path, argv: list[str]) -> None:
    """Copy the rest of this run's output into `path` (closed by the entry point at exit)."""
    close_at_exit(RunLog(path).start(argv).close)


def _read(fd: int) -> bytes:
    try:
        return os.read(fd, 65536)
    except OSError:
        return b""


def _write_all(fd: int, data: bytes) -> None:
    while data:
        data = data[os.write(fd, data) :]


def _flush_python_streams() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()
