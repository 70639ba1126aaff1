"""One stop path for SIGINT, SIGTERM and SIGHUP, from the first line of `main` to the last write.

Raising `KeyboardInterrupt` wherever Python happens to be loses data: inside an import it can
be swallowed ("Exception ignored"), inside a write it leaves half a file, and SIGTERM's default
kills without writing anything. So the entry point installs `StopSignals` at once, in *deferred*
mode: a signal is only recorded, and the run checks `requested` between frames and stops at the
next boundary. Commands that have no boundaries of their own (eval, export) switch to
*raising* mode, where a signal raises `Stopped` at once. Inside `abandonable()` (the final PGO)
a second signal raises `Abandoned`, so the run writes what it had before that optimisation.

Exit codes: 130 after SIGINT, 0 after SIGTERM or SIGHUP (a requested, clean stop); commands that
write nothing when stopped use 128 + the signal number instead (`Stopped.exit_code`).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
EXIT_SIGINT = 130


class Stopped(KeyboardInterrupt):
    """Raised in raising mode: code that cleans up on KeyboardInterrupt keeps working."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name

    @property
    def exit_code(self) -> int:
        """128 + the signal number: the command stopped before it produced its result."""
        return 128 + int(signal.Signals[self.name])


class Abandoned(BaseException):
    """A second signal inside `abandonable()`: give up that step, keep what came before."""


class StopSignals:
    """Records stop signals; see the module docstring for the two modes."""

    def __init__(self) -> None:
        self.received: list[str] = []
        self._raising = False
        self._abandonable = False
        self._previous: dict[int, Any] = {}

    def install(self) -> StopSignals:
        """Take over the stop signals (main thread only; elsewhere a no-op)."""
        if threading.current_thread() is threading.main_thread():
            for number in STOP_SIGNALS:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def uninstall(self) -> None:
        """Give the signals back to whoever had them (tests call `main` more than once)."""
        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous.clear()

    @property
    def requested(self) -> bool:
        return bool(self.received)

    @property
    def first(self) -> str | None:
        return self.received[0] if self.received else None

    @property
    def exit_code(self) -> int:
        """130 when the first signal was SIGINT, else 0 (SIGTERM / SIGHUP ask for a clean stop)."""
        return EXIT_SIGINT if self.first == "SIGINT" else 0

    def request(self, name: str) -> None:
        """Record a stop that came as a message, not a signal (the live keyframe process's parent asks)."""
        self.received.append(name)

    def check(self) -> None:
        """Raise `Stopped` if a signal came (in raising mode one could be lost inside an import)."""
        if self.received:
            raise Stopped(self.received[0])

    def _handle(self, number: int, _frame: FrameType | None) -> None:
        name = signal.Signals(number).name
        self.received.append(name)
        if self._raising:
            raise Stopped(name)
        if self._abandonable and len(self.received) >= 2:
            self._abandonable = False
            raise Abandoned(name)

    @contextmanager
    def raising(self) -> Iterator[None]:
        """Signals raise `Stopped` here; one that came earlier raises on entry."""
        self.check()
        self._raising = True
        try:
            yield
        finally:
            self._raising = False

    @contextmanager
    def abandonable(self) -> Iterator[None]:
        """A second stop signal (counting those before entry) raises `Abandoned` here."""
        if len(self.received) >= 2:
            raise Abandoned(self.received[-1])
        self._abandonable = True
        try:
            yield
        finally:
            self._abandonable = False


@contextmanager
def stops_blocked() -> Iterator[None]:
    """Hold the stop signals in this thread while a child process starts: it inherits the mask (and
    `ignore_stops` before unblocking), so a Ctrl-C to the whole process group during its start-up
    cannot kill it; this process gets the signals once the block ends, none lost."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def ignore_stops() -> None:
    """A child process's first step: the stop signals and SIGXFSZ ignored (a file-size limit fails a
    write instead of killing it), then unblocked. The parent decides when the child ends."""
    for number in (*STOP_SIGNALS, signal.SIGXFSZ):
        signal.signal(number, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


_current = StopSignals()


def stop_signals() -> StopSignals:
    """The process's `StopSignals` (installed by `vista_edge.entry.run_entry_point`)."""
    return _current


def reset_stop_signals() -> StopSignals:
    """A fresh, uninstalled `StopSignals` for the next `main` call."""
    global _current
    _current = StopSignals()
    return _current
