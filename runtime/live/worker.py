"""Keyframe work in a child process, so that the frame loop never waits for it.

Encoder, decoder, point head, graph update and PGO take milliseconds (tiny model) to
seconds (full model), and much of it holds Python's GIL (NumPy, SciPy, the graph code):
in a thread it stalls the frame loop by hundreds of milliseconds. A forked child owns the
pipeline instead. The loop `offer`s frames without waiting: a sender thread pipes the newest one
to the child whenever it is idle (frames offered meanwhile are skipped and counted), and a
reader thread collects its updates for `poll` to hand over.

The child ignores SIGINT/SIGTERM (a Ctrl-C reaches the whole process group): the parent
stops it with a message, so that its pipeline can finish and write its results.
"""

from __future__ import annotations

import multiprocessing
import pickle
import signal
import threading
import traceback
from collections.abc import Callable
from typing import Any

from runtime.live.keyframes import KeyframeBackend, KeyframeUpdate
from runtime.sources.base import Frame
from vista_edge.errors import VistaEdgeError

FRAME, STOP, IDLE, UPDATE, ERROR, FINISHED = "frame", "stop", "idle", "update", "error", "finished"


def _child_main(conn: Any, make_backend: Callable[[], KeyframeBackend], finish: Callable[..., Any]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    backend = None
    try:
        backend = make_backend()
        conn.send((IDLE, None))
        while True:
            try:
                kind, payload = conn.recv()
            except EOFError:
                return  # the parent is gone
            if kind == STOP:
                conn.send((FINISHED, finish(backend, payload)))
                return
            update = backend.process(payload)
            conn.send((UPDATE, update) if update is not None else (IDLE, None))
    except Exception as err:  # handed to the parent, which owns error reporting
        if not isinstance(err, VistaEdgeError):
            traceback.print_exc()  # a bug: keep its traceback
        try:
            conn.send((ERROR, err))
        except (pickle.PicklingError, TypeError, AttributeError):
            conn.send((ERROR, RuntimeError(f"keyframe process failed: {err!r}")))


class KeyframeProcess:
    """The pipeline in a forked child; see the module docstring.

    `make_backend` runs in the child (so ONNX sessions are created there, never forked);
    `finish(backend, info)` runs there at `stop(info)` and its picklable result is returned.
    """

    def __init__(self, make_backend: Callable[[], KeyframeBackend], finish: Callable[[Any, Any], Any]) -> None:
        context = multiprocessing.get_context("fork")
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(
            target=_child_main, args=(child_conn, make_backend, finish), name="vista-keyframes", daemon=True
        )
        self._process.start()
        child_conn.close()
        self.skipped = 0
        self._idle = False
        self._ready = False
        self._pending: Frame | None = None
        self._updates: list[KeyframeUpdate] = []
        self._error: BaseException | None = None
        self._finished: Any = None
        self._done = threading.Event()
        self._ready_event = threading.Event()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        self._reader = threading.Thread(target=self._read_loop, name="keyframe-results", daemon=True)
        self._sender = threading.Thread(target=self._send_loop, name="keyframe-frames", daemon=True)
        self._reader.start()
        self._sender.start()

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
                self._ready = True
                self._idle = True
                self._wake.notify()
            self._ready_event.set()
        self._ready_event.set()
        self._done.set()
        with self._lock:
            self._wake.notify()

    def _send_loop(self) -> None:
        """Pickling and piping a frame (~1 ms for 640x480) happens here, never in the frame loop."""
        while True:
            with self._lock:
                self._wake.wait_for(lambda: (self._idle and self._pending is not None) or self._done.is_set())
                if self._done.is_set():
                    return
                frame, self._pending, self._idle = self._pending, None, False
            self._send((FRAME, frame))

    def wait_ready(self, stop: threading.Event) -> None:
        """Block until the child has built its pipeline (model loaded), it failed, or `stop` is set."""
        while not (self._ready_event.wait(0.1) or self._done.is_set() or stop.is_set()):
            pass
        self.poll()  # raises the child's error, if that is why it stopped

    def offer(self, frame: Frame) -> None:
        """Hand over the newest frame; a frame still waiting is replaced (and counted as skipped)."""
        with self._lock:
            self.skipped += int(self._pending is not None)
            self._pending = frame
            self._wake.notify()

    def poll(self) -> list[KeyframeUpdate]:
        """Updates finished since the last poll; re-raises an error of the child."""
        with self._lock:
            if self._error is not None:
                error, self._error = self._error, None
                raise error
            updates, self._updates = self._updates, []
        return updates

    def stop(self, info: Any = None) -> Any:
        """Let the child finish its frame, run `finish(backend, info)` there, return its result."""
        with self._lock:
            self._pending = None
            failed = self._error
        if failed is None and self._process.is_alive():
            self._send((STOP, info))
            self._done.wait()
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()  # it ignores SIGTERM (see the module docstring)
            self._process.join(timeout=5.0)
        with self._lock:
            if self._error is not None:
                error, self._error = self._error, None
                raise error
        return self._finished

    def abort(self) -> None:
        """End the child now, without its finish step (the run failed); SIGKILL, as it ignores SIGTERM."""
        self._process.kill()
        self._process.join(timeout=5.0)
