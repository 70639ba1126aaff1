"""A step bar for long jobs (`vista-export` stages, `vista-edge vocab build` images): never garbage in logs.

On a terminal it is a tqdm bar on stderr — `vista-export [#####---------------] 3/6 export point_head
12.4 s` — refreshed every half second so that a stage of minutes still shows it is alive; lines
printed meanwhile go through `echo` (`tqdm.write`), which clears the bar, prints and redraws it,
and the run's log lines go above it too (`tqdm.contrib.logging`). Off a terminal (a pipe, a log
file, journald) it draws nothing, unless asked for (`--progress`): then it writes plain lines, one
per step and at most about 20 in all, with no carriage return or escape code. tqdm is imported only
for a terminal. The recorded run's frame counter is `runtime.recorded.progress.ProgressLine`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from typing import Any, TextIO

WIDTH = 20  # bar characters
TICK_S = 0.5
PLAIN_LINES = 20  # off a terminal, at most about this many step lines
FALLBACK_SIZE = os.terminal_size((80, 24))  # for a terminal that reports no size


class StepBar:
    """`begin(note)` starts a step, `note(text)` renames it, `advance()` ends it; `echo(line)` prints above it.

    `enabled`: True (also off a terminal), False, or None = only on a terminal. `echo` prints to
    stdout, the bar goes to `stream` (stderr); calling the bar is `echo`, so it stands in for `print`.
    """

    def __init__(self, total: int, label: str, *, enabled: bool | None = None, stream: TextIO | None = None) -> None:
        self.total = max(total, 1)
        self.label = label
        self.stream = stream or sys.stderr
        tty = is_terminal(self.stream)
        self.enabled = tty if enabled is None else enabled
        self.done = 0
        self._note = ""
        self._step_start = time.perf_counter()
        self._last_plain = -1
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._bar: Any = None
        self._redirect = contextlib.ExitStack()
        self._ticker: threading.Thread | None = None
        if self.enabled and tty:
            bar_format = f"{label} [{{bar:{WIDTH}}}] {{n_fmt}}/{{total_fmt}} {{desc}}"
            self._bar = terminal_bar(self.stream, self._redirect, bar_format, total=self.total, leave=False)
            self._ticker = threading.Thread(target=self._tick, name="progress-bar", daemon=True)
            self._ticker.start()

    def __call__(self, line: str) -> None:
        self.echo(line)

    def begin(self, note: str) -> None:
        with self._lock:
            self._note, self._step_start = note, time.perf_counter()
            if self._bar is not None:
                self._draw()
            elif self.enabled and self.done * PLAIN_LINES // self.total > self._last_plain:
                self._last_plain = self.done * PLAIN_LINES // self.total
                self.stream.write(f"{self.label} [{self.done + 1}/{self.total}] {note}\n")
                self.stream.flush()

    def note(self, text: str) -> None:
        with self._lock:
            self._note = text
            if self._bar is not None:
                self._draw()

    def advance(self) -> None:
        with self._lock:
            self.done = min(self.done + 1, self.total)
            if self._bar is not None:
                self._bar.update(self.done - self._bar.n)
                self._draw()

    def echo(self, line: str) -> None:
        with self._lock:
            if self._bar is not None:
                self._bar.write(line, file=sys.stdout)
                sys.stdout.flush()
            else:
                print(line, flush=True)

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
        with self._lock:
            if self._bar is not None:
                self._bar.close()  # leave=False: the line is cleared
                self._bar = None
            self._redirect.close()

    def _draw(self) -> None:
        self._bar.set_description_str(f"{self._note} {time.perf_counter() - self._step_start:5.1f} s")

    def _tick(self) -> None:
        while not self._stop.wait(TICK_S):
            with self._lock:
                if self._bar is not None:
                    self._draw()


def terminal_bar(stream: TextIO, redirect: contextlib.ExitStack, bar_format: str, **kwargs: Any) -> Any:
    """A tqdm bar (ASCII) on the terminal `stream`; the run's log lines print above it until `redirect`
    closes. `bar_format`'s `{desc}` is the caller's text (`set_description_str`); `kwargs` go to tqdm."""
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    redirect.enter_context(logging_redirect_tqdm())
    sized = _reports_width(stream)  # else (a serial console, a bare pty) tqdm would draw an empty line
    return tqdm(
        file=stream,
        ascii="-#",
        bar_format=bar_format,
        dynamic_ncols=sized,
        ncols=None if sized else FALLBACK_SIZE.columns,
        nrows=None if sized else FALLBACK_SIZE.lines,
        **kwargs,
    )


def _reports_width(stream: TextIO) -> bool:
    try:
        return os.get_terminal_size(stream.fileno()).columns > 0
    except (AttributeError, ValueError, OSError):
        return False


def is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
