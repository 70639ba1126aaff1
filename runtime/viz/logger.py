"""The run's side of the view: a bounded queue the run drops events into, never waiting, and the view's process.

Why a process (`runtime.viz.process`) and not a thread: turning maps into point clouds, JPEG and
Rerun's Arrow batches is Python work that holds the GIL, which would stall the frame loop; a
spawned process at idle priority shares no GIL and runs only on CPU time the SLAM leaves.
`submit` is all the run calls: a put that never blocks (when the view is behind, the event is
dropped and counted); a feeder thread pickles and sends. `start` spawns the process and waits
until it has opened the targets, so a port in use or an unwritable recording is one error line
before any frame. A view that does not start in time (a CPU so busy that spawning Python and
importing rerun takes longer) is one warning, and the run goes on without it. A failure later on
(a viewer that went away, a full disk under the recording, the process gone) is one warning and
the view stops; the run goes on. `close` lets the process
drain its queue and finish the recording, within a bound: a Rerun that hangs (its file sink
blocks every flush after a write error) is ended, never waited for.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from runtime.viz.events import Event
from runtime.viz.options import VizOptions, VizTarget
from runtime.viz.process import viz_main
from vista_edge.errors import ConfigError
from vista_edge.stop import stops_blocked

log = logging.getLogger(__name__)
QUEUE_EVENTS = 64  # beyond this the view is behind: new events are dropped (counted)
START_TIMEOUT_S = 60.0  # spawning Python and importing rerun on a slow robot
CLOSE_TIMEOUT_S = 10.0  # the view may go this long without taking an event before it is ended
CLOSE_MAX_S = 120.0  # and finish at most this long after the run asked it to
_STOP = "stop"


class RateLimit:
    """True at most once per `interval_s` (the producers' side of "rate-limited")."""

    def __init__(self, hz: float) -> None:
        self.interval_s = 1.0 / hz
        self._next = 0.0

    def due(self) -> bool:
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self.interval_s
        return True


@dataclass(frozen=True)
class VizReport:
    """What reached the view: events logged and dropped by kind, and the failure that stopped it."""

    logged: dict[str, int]
    dropped: dict[str, int]
    error: str | None

    def describe(self, targets: tuple[VizTarget, ...]) -> str:
        logged = ", ".join(f"{count} {kind}" for kind, count in sorted(self.logged.items())) or "nothing"
        where = ", ".join(str(t.path) if t.kind == "save" else t.kind for t in targets)
        dropped = sum(self.dropped.values())
        stopped = f"; the view stopped: {self.error}" if self.error else ""
        return f"viz: logged {logged} ({dropped} dropped) -> {where}{stopped}"


class VizLogger:
    """See the module docstring; `conf_thres` is the run's `point_conf_thres` (the clouds' filter)."""

    def __init__(self, options: VizOptions, conf_thres: float) -> None:
        self.options = options
        self.conf_thres = conf_thres
        context = multiprocessing.get_context("spawn")
        # a plain queue and pipes, no multiprocessing.Queue: its semaphores would need the resource
        # tracker, which the live run stops with the keyframe process (runtime.keyframes.process)
        self._queue: queue.Queue[Any] = queue.Queue(QUEUE_EVENTS)
        child_events, self._events = context.Pipe(duplex=False)
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(
            target=viz_main,
            args=(options, conf_thres, child_events, child_conn, os.getpid()),
            name="vista-edge-viz",
            daemon=True,
        )
        self._feeder = threading.Thread(target=self._feed, name="viz-feed", daemon=True)
        self._dropped: Counter[str] = Counter()
        self._stopped = False
        self._stop_reason: str | None = None

    @property
    def dropped(self) -> int:
        """Events dropped so far on this side (the view was behind, or stopped)."""
        return sum(self._dropped.values())

    @property
    def serves_web(self) -> bool:
        """A web viewer is up (one that never started or has stopped keeps nobody waiting)."""
        return not self._stopped and any(target.kind == "web" for target in self.options.targets)

    def start(self) -> None:
        """Spawn the view and wait until its targets are open; ConfigError with the fix when one is not.

        A view that has not answered within START_TIMEOUT_S is ended with one warning: the run goes on."""
        with stops_blocked():
            self._process.start()
        if not self._conn.poll(START_TIMEOUT_S):
            self._process.kill()
            self._stop_with(f"the view did not start within {START_TIMEOUT_S:g} s on this busy CPU")
            return
        kind, payload = self._conn.recv()
        if kind == "error":
            self._process.join(CLOSE_TIMEOUT_S)
            raise ConfigError(payload)
        for line in payload:
            log.info("%s", line)
        self._feeder.start()

    def submit(self, event: Event, wait_s: float = 0.0) -> bool:
        """Queue `event` for the view; False (dropped, counted) when the view is behind or stopped.

        The frame loop never waits; `wait_s` is for a run whose frames are done (its final map)."""
        if not self._stopped:
            try:
                self._queue.put(event, timeout=wait_s) if wait_s > 0 else self._queue.put_nowait(event)
                return True
            except queue.Full:
                pass
        self._dropped[type(event).__name__] += 1
        return False

    def run_done(self) -> None:
        """The run's own work is done (its outputs are written): the view goes back to normal priority,
        so its last events and the recording's end do not wait for an idle CPU."""
        normal_priority(self._process.pid)

    def _feed(self) -> None:
        """Pickle and send queued events to the view (this thread waits when the view is behind, not the run)."""
        while True:
            event = self._queue.get()
            try:
                self._events.send(event)
            except (OSError, EOFError):
                self._stop_with(f"the view process ended (exit code {self._process.exitcode})")
                return
            if isinstance(event, str):
                return

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> VizReport:
        """Let the view log what is queued and finish the recording, then end it.

        It runs at normal priority from here on (the run's own work is done), and may take as long
        as it keeps taking events, but not `timeout_s` without taking one, nor `CLOSE_MAX_S` in all.
        """
        logged: dict[str, int] = {}
        dropped = Counter(self._dropped)
        error = None
        try:
            if self._stopped:
                error = self._stop_reason
                raise EOFError
            self.run_done()
            self._queue.put(_STOP, timeout=timeout_s)
            if self._finished(timeout_s):
                logged, child_dropped, error = self._conn.recv()
                dropped.update(child_dropped)
            else:
                error = "the view did not finish in time"
        except (queue.Full, EOFError, OSError):
            error = error or f"the view process ended (exit code {self._process.exitcode})"
        self._process.join(timeout_s)
        if self._process.is_alive():
            self._process.kill()
        return VizReport(logged, dict(dropped), error)

    def _finished(self, stall_s: float) -> bool:
        """Wait for the view's report while it drains the queue; False when it stalls or takes too long."""
        start = progress = time.monotonic()
        waiting = self._queue.qsize()
        while not self._conn.poll(0.2):
            now = time.monotonic()
            if self._queue.qsize() < waiting:
                waiting, progress = self._queue.qsize(), now
            if now - progress > stall_s or now - start > CLOSE_MAX_S or not self._process.is_alive():
                return self._conn.poll(0)
        return True

    def _stop_with(self, error: str) -> None:
        self._stopped = True
        self._stop_reason = error
        log.warning(f"viz stopped ({error}); the run goes on")


def normal_priority(pid: int | None) -> None:
    """Put the view back on the normal scheduler (from SCHED_IDLE; allowed without privileges).

    Where it had to use nice 19 instead, that stays: only a privileged process may lower a nice value."""
    if pid is None:
        return
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))


def start_viz(options: VizOptions, conf_thres: float) -> VizLogger | None:
    """A started `VizLogger` for the run's targets, or None when there is none (rerun is then never imported)."""
    if not options.targets:
        return None
    logger = VizLogger(options, conf_thres)
    logger.start()
    return logger


def end_viz(logger: VizLogger | None, stopped: Callable[[], bool]) -> None:
    """A web viewer stays up until a stop signal (`stopped()`); then finish the view and say what reached it."""
    if logger is None:
        return
    logger.run_done()  # a web viewer still being browsed is served at normal priority
    if logger.serves_web and not stopped():
        log.info("viz: the run is done; the web viewer stays up until Ctrl-C")
        while not stopped():
            time.sleep(0.2)
    log.info("%s", logger.close().describe(logger.options.targets))
