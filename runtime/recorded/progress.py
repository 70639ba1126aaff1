"""The progress line of recorded runs: frames done / total, FPS, keyframes, loops, last PGO time.

Redrawn in place on a terminal (at most 10 times a second); on a pipe or log file one line
every 100 frames, so logs stay readable.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

REDRAW_SECONDS = 0.1
LOG_EVERY_FRAMES = 100


class ProgressLine:
    """Call `update(slam, step_result)` per frame and `close()` at the end."""

    def __init__(self, total: int | None, *, enabled: bool = True, stream: TextIO | None = None) -> None:
        self.total = total
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._start = time.perf_counter()
        self._last_draw = 0.0
        self._drawn = False

    def text(self, slam: Any) -> str:
        stats = slam.stats()
        elapsed = max(time.perf_counter() - self._start, 1e-9)
        done = f"{stats.frames}/{self.total}" if self.total else f"{stats.frames}"
        percent = f" {100 * stats.frames / self.total:3.0f}%" if self.total else ""
        return (
            f"[{done}]{percent} {stats.frames / elapsed:5.1f} fps | keyframes {stats.keyframes} | "
            f"loops {stats.loops_accepted} | last PGO {stats.last_pgo_seconds:.2f} s"
        )

    def update(self, slam: Any, result: Any) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            if now - self._last_draw >= REDRAW_SECONDS or (self.total and result.frame_index + 1 >= self.total):
                self.stream.write("\r" + self.text(slam) + "\033[K")
                self.stream.flush()
                self._last_draw, self._drawn = now, True
        elif (result.frame_index + 1) % LOG_EVERY_FRAMES == 0:
            self.stream.write(self.text(slam) + "\n")

    def close(self) -> None:
        if self.enabled and self.tty and self._drawn:
            self.stream.write("\n")
            self._drawn = False
