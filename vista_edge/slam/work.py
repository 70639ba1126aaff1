"""Keyframe work waiting to run: typed units in arrival order.

A live keyframe's `step()` runs only its first pass; its other neighbour passes, its loop search
and any PGO due are queued here and run one at a time by `Slam.run_deferred()`, so the caller
can place the next keyframe's anchor in between. A keyframe is complete once none of its units
waits. Under sustained load only extra neighbour passes may be shed (`shed`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from enum import Enum


class WorkKind(Enum):
    """What a unit does."""

    PASS = "pass"  # one of a keyframe's neighbour passes after its first
    LOOPS = "loops"  # the keyframe's loop search and its loop passes
    PGO = "pgo"  # a windowed pose-graph optimisation


@dataclass(frozen=True)
class WorkUnit:
    """One unit of keyframe `view`'s work; `run()` does it."""

    view: int
    kind: WorkKind
    run: Callable[[], object]


class WorkQueue:
    """Units in the order they were queued; `interrupted` says a unit raised (Ctrl-C) while running."""

    def __init__(self) -> None:
        self._units: deque[WorkUnit] = deque()
        self._running = False

    def add(self, view: int, kind: WorkKind, run: Callable[[], object]) -> None:
        self._units.append(WorkUnit(view, kind, run))

    def __len__(self) -> int:
        return len(self._units)

    def __iter__(self) -> Iterator[WorkUnit]:
        return iter(self._units)

    def run_next(self) -> None:
        """Run the oldest unit (the queue must not be empty)."""
        unit = self._units.popleft()
        self._running = True
        unit.run()
        self._running = False

    @property
    def interrupted(self) -> bool:
        """A unit started and never returned: its keyframe is incomplete."""
        return self._running

    def clear(self) -> None:
        self._units.clear()

    def first_view(self, default: int) -> int:
        """The keyframe of the oldest waiting unit (`default` when none waits)."""
        return self._units[0].view if self._units else default

    def shed(self, kind: WorkKind, max_units: int) -> int:
        """Drop the oldest units of `kind` while more than `max_units` units wait; returns how many."""
        shed = 0
        while len(self._units) > max_units:
            index = next((k for k, unit in enumerate(self._units) if unit.kind is kind), None)
            if index is None:
                break
            del self._units[index]
            shed += 1
        return shed
