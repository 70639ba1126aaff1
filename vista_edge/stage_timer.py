"""Seconds per pipeline stage, the rows of the paper's timing table."""

from __future__ import annotations

import time
from collections.abc import Callable

STAGES = ("load", "encoder", "decoder", "loop_detection", "graph", "optimisation")


class StageTimer:
    """Accumulates spans of `clock` per stage name.

    The default clock is wall time (`time.perf_counter`), what a user waits for; benchmarks on a
    shared machine pass `time.process_time` to count only this process's CPU.
    """

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.clock = clock
        self._seconds = dict.fromkeys(STAGES, 0.0)

    def stage(self, name: str) -> _Span:
        """`with timer.stage("graph"): ...` adds the block's duration to that stage."""
        return _Span(self, name)

    def add(self, name: str, seconds: float) -> None:
        self._seconds[name] = self._seconds.get(name, 0.0) + seconds

    def seconds(self, name: str) -> float:
        return self._seconds.get(name, 0.0)


class _Span:
    """One timed block (a plain class: a generator context manager costs more per keyframe)."""

    __slots__ = ("_name", "_start", "_timer")

    def __init__(self, timer: StageTimer, name: str) -> None:
        self._timer = timer
        self._name = name
        self._start = 0.0

    def __enter__(self) -> None:
        self._start = self._timer.clock()

    def __exit__(self, *exc_info: object) -> None:
        self._timer.add(self._name, self._timer.clock() - self._start)
