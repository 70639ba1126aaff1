"""A step bar for long jobs (`vista-export` stages, `vista-edge vocab build` images): never garbage in logs.

On a terminal it is one stderr line redrawn in place — `[#####-----] 3/6 export point_head 12.4 s`
— ticking every half second so that a stage of minutes still shows it is alive; lines printed
meanwhile go through `echo`, which clears the bar, prints and redraws it. Off a terminal (a pipe,
a log file, journald) it draws nothing, unless asked for (`--progress`): then it writes plain
lines, one per step and at most about 20 in all, with no carriage return or escape code. The
recorded run's frame counter is `runtime.cli.progress.ProgressLine`.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

WIDTH = 20  # bar characters
TICK_S = 0.5
PLAIN_LINES = 20  # off a terminal, at most about this many step lines


class ProgressBar:
    """`begin(note)` starts a step, `note(text)` renames it, `advance()` ends it; `echo(line)` prints above it.

    `enabled`: True (also off a terminal), False, or None = only on a terminal. `echo` prints to
    stdout, the bar goes to `stream` (stderr); calling the bar is `echo`, so it stands in for `print`.
    """

    def __init__(self, total: int, label: str, *, enabled: bool | None = None, stream: TextIO | None = None) -> None:
        self.total = max(total, 1)
        self.label = label
        self.stream = stream or sys.stderr
        tty = _isatty(self.stream)
        self.enabled = tty if enabled is None else enabled
        self.redraw = self.enabled and tty
        self.done = 0
        self._note = ""
        self._step_start = time.perf_counter()
        self._drawn = False
        self._last_plain = -1
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        if self.redraw:
            self._ticker = threading.Thread(target=self._tick, name="progress-bar", daemon=True)
            self._ticker.start()

    def __call__(self, line: str) -> None:
        self.echo(line)

    def begin(self, note: str) -> None:
        with self._lock:
            self._note, self._step_start = note, time.perf_counter()
            if self.redraw:
                self._draw()
            elif self.enabled and self.done * PLAIN_LINES // self.total > self._last_plain:
                self._last_plain = self.done * PLAIN_LINES // self.total
                self.stream.write(f"{self.label} [{self.done + 1}/{self.total}] {note}\n")
                self.stream.flush()

    def note(self, text: str) -> None:
        with self._lock:
            self._note = text
            if self.redraw:
                self._draw()

    def advance(self) -> None:
        with self._lock:
            self.done = min(self.done + 1, self.total)
            if self.redraw:
                self._draw()

    def echo(self, line: str) -> None:
        with self._lock:
            self._clear()
            print(line, flush=True)
            if self.redraw:
                self._draw()

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
        with self._lock:
            self._clear()

    def text(self) -> str:
        filled = WIDTH * self.done // self.total
        elapsed = time.perf_counter() - self._step_start
        bar = "#" * filled + "-" * (WIDTH - filled)
        return f"{self.label} [{bar}] {self.done}/{self.total} {self._note} {elapsed:5.1f} s"

    def _draw(self) -> None:
        self.stream.write("\r" + self.text() + "\033[K")
        self.stream.flush()
        self._drawn = True

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._drawn = False

    def _tick(self) -> None:
        while not self._stop.wait(TICK_S):
            with self._lock:
                self._draw()


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
