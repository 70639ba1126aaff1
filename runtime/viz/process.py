"""The view's process: opens the targets, logs events until told to stop, reports, finishes the recording.

Spawned by `runtime.viz.logger.VizLogger`; the only process that imports `rerun`. It ignores the
stop signals (a Ctrl-C reaches the whole process group; the run decides when the view ends),
starts at the run's priority (importing rerun and opening the targets must not wait for an idle
CPU, which a robot whose network keeps every core busy never has), then lowers itself to idle
priority before the first event, and exits by itself when the run is gone.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
from collections import Counter
from typing import Any

from runtime.viz.options import VizOptions, VizTarget
from vista_edge.errors import ConfigError
from vista_edge.program import configure
from vista_edge.stop import ignore_stops

log = logging.getLogger(__name__)
SERVER_MEMORY = "512MiB"  # what the robot's gRPC server keeps for late viewers (oldest dropped first)
FLUSH_TIMEOUT_S = 5.0
NICENESS = 19  # where SCHED_IDLE is missing: the view still yields the CPU to the SLAM
PARENT_CHECK_S = 1.0


def viz_main(options: VizOptions, conf_thres: float, events: Any, conn: Any, parent: int) -> None:
    """Open the targets, log events until told to stop (or the parent is gone), report, finish."""
    ignore_stops()
    configure()  # a spawned process starts with logging unset: its warnings read as the run's
    _leave_resource_tracker()
    try:
        stream, lines = _open(options)
    except ConfigError as err:
        conn.send(("error", str(err)))
        return
    from runtime.viz.scene import RerunScene

    conn.send(("ready", lines))
    _idle_priority()  # from here on the view only gets what the SLAM leaves
    scene = RerunScene(stream, view_max=options.view_max, conf_thres=conf_thres)
    logged: Counter[str] = Counter()
    dropped: Counter[str] = Counter()
    error = None
    while True:
        if not events.poll(PARENT_CHECK_S):
            if os.getppid() != parent:
                os._exit(0)  # the run was killed: nothing to report to
            continue
        try:
            event = events.recv()
        except EOFError:
            os._exit(0)
        if isinstance(event, str):
            break
        if error is not None:
            dropped[type(event).__name__] += 1
            continue
        try:
            scene.log(event)
            logged[type(event).__name__] += 1
        except Exception as err:  # a view that fails must not fail the run
            error = f"{type(err).__name__}: {err}"
            log.warning(f"viz stopped ({error}); the run goes on")
    try:
        stream.flush(timeout_sec=FLUSH_TIMEOUT_S)
    except RuntimeError as err:  # a full disk: Rerun's file sink hangs every later flush and its exit
        error = error or f"the recording could not be finished ({err}); it holds what was written before"
        conn.send((dict(logged), dict(dropped), error))
        os._exit(0)
    conn.send((dict(logged), dict(dropped), error))
    stream.disconnect()  # the recording's footer


def _idle_priority() -> None:
    """Run only on CPU time the frame loop and the keyframe process leave (Linux SCHED_IDLE), else nice 19."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(NICENESS)


def _leave_resource_tracker() -> None:
    """Close the resource tracker's pipe that spawning handed us (we register nothing): a live run
    stops the tracker with its keyframe process and would wait for every process holding it."""
    from multiprocessing import resource_tracker

    fd = getattr(resource_tracker._resource_tracker, "_fd", None)
    if fd is not None:
        with contextlib.suppress(OSError):
            os.close(fd)
        resource_tracker._resource_tracker._fd = None


def _open(options: VizOptions) -> tuple[Any, list[str]]:
    """The recording stream with every target as a sink, and the lines to print; ConfigError naming the fix."""
    import uuid

    import rerun as rr

    from runtime.viz.scene import blueprint

    stream = rr.RecordingStream("vista-edge", recording_id=str(uuid.uuid4()))
    sinks, lines = [], []
    names = ", ".join(f"save:{t.path}" if t.kind == "save" else t.kind for t in options.targets)
    try:
        for target in options.targets:
            if target.kind == "save":
                target.path.absolute().parent.mkdir(parents=True, exist_ok=True)
                sinks.append(rr.FileSink(str(target.path)))
            elif target.kind == "web":
                sinks.append(rr.GrpcServerSink(port=target.grpc_port, server_memory_limit=SERVER_MEMORY))
            else:
                sinks.append(rr.GrpcSink(target.url))
        stream.set_sinks(*sinks, default_blueprint=blueprint())
        for target in options.targets:
            if target.kind == "web":
                rr.serve_web_viewer(web_port=target.web_port, open_browser=False)
                lines.append(_web_line(target))
    except (RuntimeError, ValueError, OSError) as err:
        raise ConfigError(f"--viz: cannot open {names} ({err}): choose other ports or paths") from None
    return stream, lines


def _web_line(target: VizTarget) -> str:
    host = socket.gethostname()
    return (
        f"viz: open http://{host}:{target.web_port}/?url=rerun%2Bhttp://{host}:{target.grpc_port}/proxy "
        f"in a browser (web viewer port {target.web_port}, gRPC port {target.grpc_port}; "
        "use this machine's address if its name does not resolve)"
    )
