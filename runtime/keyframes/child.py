"""The keyframe process's child side: its loop, its view of the pipe, and what a job must provide.

The child ignores stop signals (the parent stops it with a message), keeps glibc's mmap threshold
fixed (flat memory on long flights), exits by itself within `PARENT_CHECK_S` when the parent
disappears, and hands every failure to the parent, which owns error reporting.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterator
from typing import Any, Protocol

from runtime.keyframes.backend import MapSnapshot
from runtime.keyframes.protocol import (
    Failed,
    Finished,
    FrameOffer,
    Go,
    Phase,
    Ready,
    Shorten,
    Stop,
    ToChild,
    Update,
    Urgent,
    Want,
)
from runtime.sources.base import Frame
from vista_edge.errors import VistaEdgeError
from vista_edge.program import configure
from vista_edge.stop import Abandoned, ignore_stops, stop_signals

PARENT_CHECK_S = 1.0
M_MMAP_THRESHOLD = -3  # glibc mallopt parameter
MMAP_THRESHOLD_BYTES = 128 * 1024
PHASE_WAIT_S = 90.0  # a watcher in the parent may hold a phase (the fault harness, up to a minute)
ABANDON_SIGNAL = signal.SIGUSR1  # the inbox thread interrupts the child's main thread with it


class FinishControl(Protocol):
    """What a job's final work sees of the parent (`_Inbox` in the child)."""

    @property
    def shortened(self) -> bool: ...

    def phase(self, name: str) -> None: ...

    def abandonable(self) -> contextlib.AbstractContextManager[None]: ...


class KeyframeBackend(Protocol):
    """The pipeline a job builds (`runtime.keyframes.backend.SlamBackend`): what the child's loop calls."""

    def wants_frame(self, urgent: bool) -> bool: ...

    def take_frame(self, frame: Frame) -> MapSnapshot | None: ...

    def run_deferred(self) -> MapSnapshot | None: ...


class KeyframeJob(Protocol):
    """What runs in the child: `build()` the pipeline, `finish(backend, request, control)` at the end.

    `finish` calls `control.phase(name)` at each of its phases and runs what a second stop may
    cut short inside `control.abandonable()`, which raises `vista_edge.stop.Abandoned` then.
    """

    def build(self) -> KeyframeBackend: ...

    def finish(self, backend: Any, request: Any, control: FinishControl) -> Any: ...


class _Inbox:
    """The child's view of the pipe: the newest frame, the urgent flag, stop and shorten requests."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.urgent = False
        self.stop_request: Any = None
        self.report_phases = False
        self.stopping = threading.Event()
        self.shorten = threading.Event()
        self._go = threading.Event()
        self._abandonable = False  # read by the signal handler, in the main thread
        self._main = threading.main_thread().ident
        self._frame: Frame | None = None
        self._arrived = threading.Condition()
        signal.signal(ABANDON_SIGNAL, self._abandon)
        threading.Thread(target=self._read, name="keyframe-inbox", daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                message: ToChild = self.conn.recv()
            except (EOFError, OSError):
                os._exit(0)  # the parent is gone: nobody wants the results
            with self._arrived:
                match message:
                    case FrameOffer(frame):
                        self._frame = frame
                    case Urgent(value):
                        self.urgent = value
                    case Stop(request, phases):
                        self.stop_request = request
                        self.report_phases = phases
                        self.stopping.set()
                        stop_signals().request("stop")  # work that waits (a remote frontend's retries) gives up
                    case Shorten():
                        self.shorten.set()
                        if self._abandonable and self._main is not None:
                            signal.pthread_kill(self._main, ABANDON_SIGNAL)
                    case Go():
                        self._go.set()
                self._arrived.notify_all()

    def want_frame(self) -> Frame | None:
        """Ask the parent for its newest frame and wait for it; None when stopping."""
        self.conn.send(Want())
        with self._arrived:
            while self._frame is None and not self.stopping.is_set():
                self._arrived.wait(0.5)
            frame, self._frame = self._frame, None
        return frame

    # -- FinishControl ----------------------------------------------------------------------

    @property
    def shortened(self) -> bool:
        return self.shorten.is_set()

    def phase(self, name: str) -> None:
        """Tell a watching parent that phase `name` starts and wait for its go-ahead (it may hold there)."""
        if not self.report_phases:
            return
        self._go.clear()
        self.conn.send(Phase(name))
        self._go.wait(PHASE_WAIT_S)

    @contextlib.contextmanager
    def abandonable(self) -> Iterator[None]:
        """A `Shorten` before or inside this block raises `Abandoned` (at once, or at the next bytecode)."""
        self._abandonable = True
        try:
            if self.shorten.is_set():
                raise Abandoned("shorten")
            yield
        finally:
            self._abandonable = False

    def _abandon(self, _number: int, _frame: Any) -> None:
        if self._abandonable:  # a late signal, after the block, changes nothing
            self._abandonable = False
            raise Abandoned("shorten")


def _watch_parent(parent: int) -> None:
    """Exit when the parent dies without a word (SIGKILL): a spawned child is not killed with it."""
    while True:
        time.sleep(PARENT_CHECK_S)
        if os.getppid() != parent:
            os._exit(0)


def _fixed_mmap_threshold() -> None:
    """Keep glibc returning freed keyframe-sized blocks to the OS (flat memory on long flights).

    glibc raises its mmap threshold after every freed large block, so later frames and maps
    (~0.2 MB each) come from the heap, whose fragments it never gives back; a fixed threshold
    keeps them in their own mappings. A no-op where there is no glibc.
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    except (OSError, AttributeError):
        pass


def child_main(conn: Any, job: KeyframeJob, parent: int, levels: dict[str, int] | None = None) -> None:
    ignore_stops()
    configure(levels=levels)  # a spawned process starts with logging unset: its lines read as the parent's
    _fixed_mmap_threshold()
    threading.Thread(target=_watch_parent, args=(parent,), name="keyframe-parent", daemon=True).start()
    try:
        backend = job.build()
        inbox = _Inbox(conn)
        conn.send(Ready())
        while not inbox.stopping.is_set():
            if backend.wants_frame(inbox.urgent):
                frame = inbox.want_frame()
                snapshot = None if frame is None else backend.take_frame(frame)
            else:
                snapshot = backend.run_deferred()
            if snapshot is not None:
                conn.send(Update(snapshot))
        conn.send(Finished(job.finish(backend, inbox.stop_request, inbox)))
    except Exception as err:  # handed to the parent, which owns error reporting
        if not isinstance(err, VistaEdgeError):
            traceback.print_exc()  # a bug: keep its traceback
        try:
            conn.send(Failed(err))
        except (pickle.PicklingError, TypeError, AttributeError):
            conn.send(Failed(RuntimeError(f"keyframe process failed: {err!r}")))
    # An abandoned PGO may still run in its worker thread: nobody needs it, do not wait for it.
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(0)
