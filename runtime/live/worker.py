"""Keyframe work in a child process, so that the frame loop never waits for it.

Encoder, decoder, point head, graph update and PGO take milliseconds (tiny model) to
seconds (full model), and much of it holds Python's GIL: in a thread it would stall the frame
loop. A child process owns the pipeline instead. It is started with `spawn` (a fork of this
threaded parent could inherit a held lock), builds its pipeline from a picklable job, and
works in priority order:

1. an **anchor** — a new frame through the keyframe rule and, if it is a keyframe, its encoding
   and its pass with the newest keyframe, published at once as a `MapSnapshot` — whenever it
   has no queued work, or the frame loop says tracking needs a new keyframe (`urgent`);
2. otherwise one queued unit (another neighbour pass, a loop search, a PGO).

The child asks for a frame (`WANT`) only when it is about to take one, and the parent's
sender thread answers with the newest frame it has: no frame queue builds up anywhere.
The child ignores SIGINT/SIGTERM (a Ctrl-C reaches the whole process group): the parent stops
it with a message so that it can finish and write its results, and it exits by itself if the
parent disappears. Every wait on it is bounded.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import threading
import time
import traceback
from typing import Any, Protocol

from runtime.live.keyframes import MapSnapshot
from runtime.sources.base import Frame
from vista_edge.errors import VistaEdgeError

FRAME, STOP, SHORTEN, URGENT, WANT, READY, UPDATE, ERROR, FINISHED = (
    "frame",
    "stop",
    "shorten",
    "urgent",
    "want",
    "ready",
    "update",
    "error",
    "finished",
)
PARENT_CHECK_S = 1.0
START_TIMEOUT_S = 300.0  # loading a full-size model on a slow robot
FINISH_TIMEOUT_S = 600.0  # the final PGO and write of a long flight


class KeyframeJob(Protocol):
    """What runs in the child: `build()` the pipeline, `finish(backend, info, shorten)` at the end."""

    def build(self) -> Any: ...

    def finish(self, backend: Any, info: Any, shorten: threading.Event) -> Any: ...


class _Inbox:
    """The child's view of the pipe: the newest frame, the urgent flag, stop and shorten requests."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.urgent = False
        self.stop_info: Any = None
        self.stopping = threading.Event()
        self.shorten = threading.Event()
        self._frame: Frame | None = None
        self._arrived = threading.Condition()
        threading.Thread(target=self._read, name="keyframe-inbox", daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                kind, payload = self.conn.recv()
            except (EOFError, OSError):
                os._exit(0)  # the parent is gone: nobody wants the results
            with self._arrived:
                if kind == FRAME:
                    self._frame = payload
                elif kind == URGENT:
                    self.urgent = bool(payload)
                elif kind == STOP:
                    self.stop_info = payload
                    self.stopping.set()
                elif kind == SHORTEN:
                    self.shorten.set()
                self._arrived.notify_all()

    def want_frame(self) -> Frame | None:
        """Ask the parent for its newest frame and wait for it; None when stopping."""
        self.conn.send((WANT, None))
        with self._arrived:
            while self._frame is None and not self.stopping.is_set():
                self._arrived.wait(0.5)
            frame, self._frame = self._frame, None
        return frame


def _watch_parent(parent: int) -> None:
    """Exit when the parent dies without a word (SIGKILL): a spawned child is not killed with it."""
    while True:
        time.sleep(PARENT_CHECK_S)
        if os.getppid() != parent:
            os._exit(0)


def _child_main(conn: Any, job: KeyframeJob, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), name="keyframe-parent", daemon=True).start()
    try:
        backend = job.build()
        inbox = _Inbox(conn)
        conn.send((READY, None))
        while not inbox.stopping.is_set():
            if backend.backlog == 0 or inbox.urgent:
                frame = inbox.want_frame()
                snapshot = None if frame is None else backend.take_frame(frame)
            else:
                snapshot = backend.run_deferred()
            if snapshot is not None:
                conn.send((UPDATE, snapshot))
        conn.send((FINISHED, job.finish(backend, inbox.stop_info, inbox.shorten)))
    except Exception as err:  # handed to the parent, which owns error reporting
        if not isinstance(err, VistaEdgeError):
            traceback.print_exc()  # a bug: keep its traceback
        try:
            conn.send((ERROR, err))
        except (pickle.PicklingError, TypeError, AttributeError):
            conn.send((ERROR, RuntimeError(f"keyframe process failed: {err!r}")))


class KeyframeProcess:
    """The pipeline in a spawned child; see the module docstring."""

    def __init__(self, job: KeyframeJob) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(
            target=_child_main, args=(child_conn, job, os.getpid()), name="vista-keyframes", daemon=True
        )
        self._process.start()
        child_conn.close()
        self.offered = 0
        self.sent = 0
        self._wanted = False
        self._urgent = False
        self._urgent_sent = False
        self._pending: Frame | None = None
        self._updates: list[MapSnapshot] = []
        self._error: BaseException | None = None
        self._finished: Any = None
        self._done = threading.Event()
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        threading.Thread(target=self._read_loop, name="keyframe-results", daemon=True).start()
        threading.Thread(target=self._send_loop, name="keyframe-frames", daemon=True).start()

    def _send(self, message: tuple[str, Any]) -> None:
        with self._send_lock:
            self._conn.send(message)

    def _read_loop(self) -> None:
        while True:
            try:
                kind, payload = self._conn.recv()
            except (EOFError, OSError):
                with self._lock:
                    if self._finished is None and self._error is None:
                        self._error = RuntimeError("the keyframe process died (out of memory?)")
                break
            if kind == FINISHED:
                self._finished = payload
                break
            if kind == ERROR:
                with self._lock:
                    self._error = payload
                break
            with self._lock:
                if kind == UPDATE:
                    self._updates.append(payload)
                elif kind == WANT:
                    self._wanted = True
                elif kind == READY:
                    self._ready.set()
                self._wake.notify()
        self._ready.set()
        self._done.set()
        with self._lock:
            self._wake.notify()

    def _send_loop(self) -> None:
        """Pickling and piping a frame (~1 ms for 640x480) happens here, never in the frame loop."""
        while True:
            with self._lock:
                self._wake.wait_for(
                    lambda: (
                        (self._wanted and self._pending is not None)
                        or self._urgent != self._urgent_sent
                        or self._done.is_set()
                    )
                )
                if self._done.is_set():
                    return
                urgent = None
                if self._urgent != self._urgent_sent:
                    urgent = self._urgent_sent = self._urgent
                frame = None
                if self._wanted and self._pending is not None:
                    frame, self._pending, self._wanted = self._pending, None, False
                    self.sent += 1
            try:
                if urgent is not None:
                    self._send((URGENT, urgent))
                if frame is not None:
                    self._send((FRAME, frame))
            except (BrokenPipeError, OSError):
                return  # the child is gone; the reader reports it

    def wait_ready(self, stop: threading.Event) -> None:
        """Block until the child has built its pipeline (model loaded), it failed, or `stop` is set."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (self._ready.wait(0.1) or stop.is_set()):
            if time.monotonic() > deadline:
                raise RuntimeError(f"the keyframe process did not start within {START_TIMEOUT_S:.0f} s")
        self.poll()  # raises the child's error, if that is why it stopped

    def offer(self, frame: Frame, *, urgent: bool = False) -> None:
        """Hand over the newest frame (never waits); `urgent`: tracking needs a new keyframe soon."""
        with self._lock:
            self.offered += 1
            self._pending = frame
            self._urgent = urgent
            self._wake.notify()

    def poll(self) -> list[MapSnapshot]:
        """Snapshots published since the last poll; re-raises an error of the child."""
        with self._lock:
            if self._error is not None:
                error, self._error = self._error, None
                raise error
            updates, self._updates = self._updates, []
        return updates

    def shorten(self) -> None:
        """A second stop request: the child skips what it can of its final work (files stay complete)."""
        with contextlib.suppress(BrokenPipeError, OSError):
            self._send((SHORTEN, None))

    def stop(self, info: Any = None, timeout_s: float = FINISH_TIMEOUT_S) -> Any:
        """Let the child finish its unit, run its job's `finish` there, and return the result."""
        with self._lock:
            self._pending = None
            failed = self._error
        if failed is None and self._process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):
                self._send((STOP, info))
            self._done.wait(timeout_s)
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()  # it ignores SIGTERM (see the module docstring)
            self._process.join(timeout=5.0)
        with self._lock:
            if self._error is not None:
                error, self._error = self._error, None
                raise error
        if self._finished is None:
            raise RuntimeError(f"the keyframe process did not finish within {timeout_s:.0f} s")
        return self._finished

    def abort(self) -> None:
        """End the child now, without its finish step (the run failed); SIGKILL, as it ignores SIGTERM."""
        self._process.kill()
        self._process.join(timeout=5.0)
