"""The progress line of recorded runs: frames done / total, FPS, keyframes, loops, last PGO time.

On a terminal the line is tqdm's (`vista_edge.progress.terminal_bar`), redrawn at most 10 times a
second, with the run's log lines printed above it; on a pipe or log file the same text is one
plain line every 100 frames, so logs stay readable.
"""

from __future__ import annotations

import contextlib
import sys
import time
from typing import Any, TextIO

from vista_edge.progress import is_terminal, terminal_bar

REDRAW_SECONDS = 0.1
LOG_EVERY_FRAMES = 100


class ProgressLine:
    """Call `update(slam, step_result)` per frame and `close()` at the end."""

    def __init__(self, total: int | None, *, enabled: bool = True, stream: TextIO | None = None) -> None:
        self.total = total
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = is_terminal(self.stream)
        self._start = time.perf_counter()
        self._redirect = contextlib.ExitStack()
        self._bar: Any = None
        if enabled and self.tty:
            bar_format = "[{n_fmt}/{total_fmt}] {percentage:3.0f}% {desc}" if total else "[{n_fmt}] {desc}"
            self._bar = terminal_bar(self.stream, self._redirect, bar_format, total=total, mininterval=REDRAW_SECONDS)

    def stats(self, slam: Any) -> str:
        """`14.2 fps | keyframes 3 | loops 0 | last PGO 0.01 s`"""
        stats = slam.stats()
        elapsed = max(time.perf_counter() - self._start, 1e-9)
        return (
            f"{stats.frames / elapsed:5.1f} fps | keyframes {stats.keyframes} | "
            f"loops {stats.loops_accepted} | last PGO {stats.last_pgo_seconds:.2f} s"
        )

    def text(self, slam: Any) -> str:
        """The plain line: `[100/150]  67%  14.2 fps | keyframes 3 | loops 0 | last PGO 0.01 s`"""
        frames = slam.stats().frames
        done = f"{frames}/{self.total}" if self.total else f"{frames}"
        percent = f" {100 * frames / self.total:3.0f}%" if self.total else ""
        return f"[{done}]{percent} {self.stats(slam)}"

    def update(self, slam: Any, result: Any) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.set_description_str(self.stats(slam), refresh=False)
            self._bar.update(result.frame_index + 1 - self._bar.n)  # drawn when REDRAW_SECONDS have passed
        elif (result.frame_index + 1) % LOG_EVERY_FRAMES == 0:
            self.stream.write(self.text(slam) + "\n")

    def close(self) -> None:
        """The bar stays with its last numbers; later lines go below it."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._redirect.close()
