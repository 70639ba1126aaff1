"""The view's own thread: a bounded queue the run drops events into, never waiting, and Rerun behind it.

`submit` is all the run calls (a put that never blocks: when the thread is behind, the event is
dropped and counted). `start` opens the targets in the caller's thread, so a port in use or an
unwritable recording is one error line before any frame. A failure later on (a viewer that went
away, a full disk under the recording) is one warning and the view stops; the run goes on.
`close` drains what is queued (bounded) and finishes the recording.
"""

from __future__ import annotations

import queue
import socket
import sys
import threading
import time
import uuid
from collections import Counter
from dataclasses import dataclass
from typing import Any

from runtime.viz.events import Event
from runtime.viz.options import VizOptions, VizTarget
from vista_edge.errors import ConfigError

PROGRAM = "vista-edge"
QUEUE_EVENTS = 64  # beyond this the thread is behind: new events are dropped (counted)
SERVER_MEMORY = "512MiB"  # what the robot's gRPC server keeps for late viewers (oldest dropped first)
_STOP = object()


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
        return f"viz: logged {logged} ({dropped} dropped) -> {where}"


class VizLogger:
    """See the module docstring; `conf_thres` is the run's `point_conf_thres` (the clouds' filter)."""

    def __init__(self, options: VizOptions, conf_thres: float) -> None:
        self.options = options
        self.conf_thres = conf_thres
        self._queue: queue.Queue[Any] = queue.Queue(QUEUE_EVENTS)
        self._logged: Counter[str] = Counter()
        self._dropped: Counter[str] = Counter()
        self._error: str | None = None
        self._thread: threading.Thread | None = None
        self._stream: Any = None

    @property
    def dropped(self) -> int:
        """Events dropped so far (the view was behind, or stopped)."""
        return sum(self._dropped.values())

    @property
    def serves_web(self) -> bool:
        return any(target.kind == "web" for target in self.options.targets)

    def start(self) -> None:
        """Open every target (imports rerun); ConfigError with the fix when one cannot be opened."""
        import rerun as rr

        from runtime.viz.scene import RerunScene, blueprint

        stream = rr.RecordingStream("vista-edge", recording_id=str(uuid.uuid4()))
        sinks = [self._sink(rr, target) for target in self.options.targets]
        try:
            stream.set_sinks(*sinks, default_blueprint=blueprint())
        except (RuntimeError, ValueError, OSError) as err:
            raise ConfigError(f"--viz: cannot open {self._names()} ({err}): choose other ports or paths") from None
        for target in self.options.targets:
            if target.kind == "web":
                self._serve_web(rr, target)
        self._stream = stream
        scene = RerunScene(stream, view_max=self.options.view_max, conf_thres=self.conf_thres)
        self._thread = threading.Thread(target=self._run, args=(scene,), name="viz", daemon=True)
        self._thread.start()

    def submit(self, event: Event) -> None:
        """Queue `event` for the view; dropped (and counted) when the view is behind or stopped."""
        if self._error is None:
            try:
                self._queue.put_nowait(event)
                return
            except queue.Full:
                pass
        self._dropped[type(event).__name__] += 1

    def close(self, timeout_s: float = 5.0) -> VizReport:
        """Log what is queued (at most `timeout_s`), then finish the recording and the streams."""
        if self._thread is not None:
            try:
                self._queue.put(_STOP, timeout=timeout_s)
            except queue.Full:
                self._error = self._error or "still behind at the end"
            self._thread.join(timeout_s)
        if self._stream is not None:
            try:
                self._stream.flush()
            except Exception as err:  # a view that fails must not fail the run
                self._warn(err)
        return VizReport(dict(self._logged), dict(self._dropped), self._error)

    def _run(self, scene: Any) -> None:
        while (event := self._queue.get()) is not _STOP:
            if self._error is not None:
                self._dropped[type(event).__name__] += 1
                continue
            try:
                scene.log(event)
                self._logged[type(event).__name__] += 1
            except Exception as err:  # a view that fails must not fail the run
                self._warn(err)

    def _warn(self, err: BaseException) -> None:
        if self._error is None:
            self._error = f"{type(err).__name__}: {err}"
            print(f"{PROGRAM}: warning: viz stopped ({self._error}); the run goes on", file=sys.stderr)

    def _sink(self, rr: Any, target: VizTarget) -> Any:
        if target.kind == "save":
            try:
                target.path.absolute().parent.mkdir(parents=True, exist_ok=True)
                return rr.FileSink(str(target.path))
            except (OSError, RuntimeError) as err:
                problem = f"--viz save:{target.path}: cannot create it ({err})"
                raise ConfigError(f"{problem}: choose a writable path") from None
        if target.kind == "web":
            return rr.GrpcServerSink(port=target.grpc_port, server_memory_limit=SERVER_MEMORY)
        return rr.GrpcSink(target.url)

    def _serve_web(self, rr: Any, target: VizTarget) -> None:
        try:
            rr.serve_web_viewer(web_port=target.web_port, open_browser=False)
        except RuntimeError as err:
            raise ConfigError(
                f"--viz web: cannot serve the web viewer on port {target.web_port} ({err}): "
                "choose free ports with --viz web:HTTP_PORT:GRPC_PORT"
            ) from None
        host = socket.gethostname()
        print(
            f"{PROGRAM}: viz: open http://{host}:{target.web_port}/?url=rerun%2Bhttp://{host}:{target.grpc_port}/proxy "
            f"in a browser (web viewer port {target.web_port}, gRPC port {target.grpc_port}; "
            "use this machine's address if its name does not resolve)",
            file=sys.stderr,
        )

    def _names(self) -> str:
        return ", ".join(f"save:{t.path}" if t.kind == "save" else t.kind for t in self.options.targets)


def start_viz(options: VizOptions, conf_thres: float) -> VizLogger | None:
    """A started `VizLogger` for the run's targets, or None when there is none (rerun is then never imported)."""
    if not options.targets:
        return None
    logger = VizLogger(options, conf_thres)
    logger.start()
    return logger


def end_viz(logger: VizLogger | None, stopped: Any) -> None:
    """Finish the view and say what reached it; a web viewer stays up until a stop signal (`stopped()`)."""
    if logger is None:
        return
    print(f"{PROGRAM}: {logger.close().describe(logger.options.targets)}", file=sys.stderr)
    if logger.serves_web and not stopped():
        print(f"{PROGRAM}: viz: the run is done; the web viewer stays up until Ctrl-C", file=sys.stderr)
        while not stopped():
            time.sleep(0.2)
