"""Keyframe work in a child process, so that the frame loop never waits for it.

Encoder, decoder, point head, graph update and PGO take milliseconds (tiny model) to
seconds (full model), and much of it holds Python's GIL: in a thread it would stall the frame
loop. A child process owns the pipeline instead. It is started with `spawn` (a fork of this
threaded parent could inherit a held lock), builds its pipeline from a picklable job, and
works in priority order:

1. an **anchor** — a new frame through the keyframe rule and, if it is a keyframe, its encoding
   and its pass with the newest keyframe, published at once as a `MapSnapshot` — whenever it
   has no queued work, or the frame loop says tracking needs a new keyframe (`urgent`) and the
   queue is within its bound (`wants_frame`);
2. otherwise one queued unit (another neighbour pass, a loop search, a PGO).

The child asks for a frame (`Want`) only when it is about to take one, and the parent's
sender thread answers with the newest frame it has: no frame queue builds up anywhere.

Stopping: the child ignores SIGINT, SIGTERM and SIGHUP from its first instruction (it is
started with them blocked, so a Ctrl-C to the whole process group during its start-up cannot
kill it either) and SIGXFSZ (a file-size limit fails a write instead of killing it). The parent
stops it with a message; when the parent watches phases (`vista_edge.phases`: a fault harness
stops the run inside each one), the child's final work (`KeyframeJob.finish`) reports each phase
(`final-pgo`, `write`) and waits for the go-ahead; otherwise it just goes on. Messages are the
frozen types of `runtime.keyframes.protocol`, matched by type. A `Shorten` message
(a second stop signal) skips the final PGO, or abandons it if it is running. The child exits
by itself within a second if the parent disappears (kill -9). Every wait on it is bounded.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from runtime.keyframes.backend import MapSnapshot
from runtime.keyframes.child import KeyframeJob, child_main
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
    ToParent,
    Update,
    Urgent,
    Want,
)
from runtime.sources.base import Frame
from vista_edge.errors import KeyframeProcessError
from vista_edge.program import levels
from vista_edge.stop import stops_blocked

START_TIMEOUT_S = 300.0  # loading a full-size model on a slow robot
FINISH_TIMEOUT_S = 600.0  # the final PGO and write of a long flight
POLL_S = 0.05


def _stop_resource_tracker() -> None:
    """End multiprocessing's resource tracker (spawn starts one) with the keyframe process, not
    some moments after this process: no process of the run outlives it."""
    from multiprocessing import resource_tracker

    with contextlib.suppress(AttributeError, OSError, ChildProcessError):
        resource_tracker._resource_tracker._stop()


class KeyframeProcess:
    """The pipeline in a spawned child; see the module docstring."""

    def __init__(self, job: KeyframeJob) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(
            target=child_main, args=(child_conn, job, os.getpid(), levels()), name="vista-keyframes", daemon=True
        )
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()  # started later it would unblock SIGINT/SIGTERM for the spawn
        with stops_blocked():
            self._process.start()
        child_conn.close()
        self.offered = 0
        self.sent = 0
        self._wanted = False
        self._urgent = False
        self._urgent_sent = False
        self._pending: Frame | None = None
        self._updates: list[MapSnapshot] = []
        self._phases: list[str] = []
        self._shortened = False
        self._error: BaseException | None = None
        self._finished: Any = None
        self._done = threading.Event()
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        threading.Thread(target=self._read_loop, name="keyframe-results", daemon=True).start()
        threading.Thread(target=self._send_loop, name="keyframe-frames", daemon=True).start()

    def _send(self, message: ToChild) -> None:
        with self._send_lock:
            self._conn.send(message)

    def _read_loop(self) -> None:
        while True:
            try:
                message: ToParent = self._conn.recv()
            except (EOFError, OSError):
                died = self._death()
                with self._lock:
                    if self._finished is None and self._error is None:
                        self._error = died
                break
            if isinstance(message, Finished):
                self._finished = message.result
                break
            if isinstance(message, Failed):
                with self._lock:
                    self._error = message.error
                break
            with self._lock:
                match message:
                    case Update(snapshot):
                        self._updates.append(snapshot)
                    case Want():
                        self._wanted = True
                    case Ready():
                        self._ready.set()
                    case Phase(name):
                        self._phases.append(name)
                self._wake.notify_all()
        self._ready.set()
        self._done.set()
        with self._lock:
            self._wake.notify_all()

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
                    self._send(Urgent(urgent))
                if frame is not None:
                    self._send(FrameOffer(frame))
            except (BrokenPipeError, OSError):
                return  # the child is gone; the reader reports it

    def _death(self) -> KeyframeProcessError:
        """Why the child's pipe closed, in the words a user can act on."""
        self._process.join(timeout=2.0)
        code = self._process.exitcode
        if code is not None and code < 0:
            name = signal.Signals(-code).name
            cause = f"killed by {name}" + (", as the kernel's out-of-memory killer does" if name == "SIGKILL" else "")
        else:
            cause = f"exit code {code}"
        return KeyframeProcessError(
            f"the keyframe process died ({cause}): the live poses and live_summary.json are kept, the map "
            "and the pipeline's output folder are lost; check `dmesg` for the out-of-memory killer"
        )

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def wait_ready(self, stopped: Callable[[], bool]) -> None:
        """Block until the child has built its pipeline (model loaded), it failed, or `stopped()`."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (self._ready.wait(0.1) or stopped()):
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
        """A second stop request: the child skips (or abandons) its final PGO; files stay complete."""
        if self._shortened:
            return
        self._shortened = True
        with contextlib.suppress(BrokenPipeError, OSError):
            self._send(Shorten())

    def stop(
        self,
        request: Any = None,
        *,
        on_phase: Callable[[str], None] | None = None,
        shorten_when: Callable[[], bool] | None = None,
        timeout_s: float = FINISH_TIMEOUT_S,
    ) -> Any:
        """Let the child finish its unit, run its job's `finish` there, and return the result.

        With `on_phase`, each phase the child reaches goes to it (it may hold) before the child
        may go on; without, the child reports none. Once `shorten_when()` is true the child is
        told to cut its final work short.
        """
        with self._lock:
            self._pending = None
            failed = self._error
        if failed is None and self._process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):
                self._send(Stop(request, phases=on_phase is not None))
            deadline = time.monotonic() + timeout_s
            while not self._done.is_set() and time.monotonic() < deadline:
                if shorten_when is not None and shorten_when():
                    self.shorten()
                with self._lock:
                    self._wake.wait_for(lambda: bool(self._phases) or self._done.is_set(), timeout=POLL_S)
                    phases, self._phases = self._phases, []
                for name in phases:
                    if on_phase is not None:
                        on_phase(name)
                    if shorten_when is not None and shorten_when():
                        self.shorten()  # before the go-ahead: the child sees it when it goes on
                    with contextlib.suppress(BrokenPipeError, OSError):
                        self._send(Go())
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()  # it ignores SIGTERM (see the module docstring)
            self._process.join(timeout=5.0)
        _stop_resource_tracker()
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
        _stop_resource_tracker()
