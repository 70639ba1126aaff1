"""`vista-edge --camera … --mavlink …`: the live loop from a camera (or a paced recording) to the links.

A thin app that wires stages: check the options, start the keyframe process (spawned; it
loads the model), open the source (a missing camera fails at once), the sinks and the pose log,
wait for the model and the flight controller's ATTITUDE, then run the frame loop until the input
ends, `--duration` passes, or SIGINT/SIGTERM/SIGHUP arrives. Whatever stopped it, the keyframe
process finishes its pipeline (full PGO; a second signal skips it) and writes the pipeline's
output folder, and the loop closes `live_poses.tum`/`.csv` (appended as they went) and writes
`live_summary.json`. Then the measured capture-to-send latency is printed for VISO_DELAY_MS /
EKF2_EV_DELAY.

Python callers: `run_live(options_namespace, frontend_factory=callable)` runs the same loop with
any `vista_edge.frontend.Frontend`; the callable is pickled to the keyframe process and called
there.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from runtime.live.frames import parse_mounting
from runtime.live.loop import LiveLoop
from runtime.live.options import LiveOptions, live_options
from runtime.live.pipeline import SlamJob
from runtime.live.pose_log import PoseLog
from runtime.live.scale import MetricScale
from runtime.live.summary import evaluate_stream, live_summary, write_live_summary
from runtime.live.worker import KeyframeProcess
from runtime.outputs.sample import close_all
from vista_edge.entry import EXIT_INTERRUPTED

PROGRAM = "vista-edge"
ATTITUDE_POLL_S = 0.05
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def open_live_source(options: LiveOptions, args: argparse.Namespace) -> Any:
    """The camera, or the recording wrapped in realtime pacing."""
    if options.is_oak:
        from runtime.sources.depthai_source import DepthAISource, OakRequest

        return DepthAISource(OakRequest(options.width, options.height, options.fps, depth=options.oak_depth))
    if options.camera is not None:
        from runtime.sources.v4l2 import CameraRequest, V4L2Source

        return V4L2Source(CameraRequest(options.camera, options.width, options.height, options.fps))
    from runtime.inputs import open_source
    from runtime.sources.realtime import RealtimeSource

    return RealtimeSource(open_source(args), speed=options.realtime_speed)


def open_sinks(options: LiveOptions) -> tuple[list[Any], Any]:
    """(all sinks, the MAVLink output or None)."""
    sinks: list[Any] = []
    mavlink = None
    if options.udp_json:
        from runtime.outputs.udp_json import UdpJsonOutput, parse_udp_target

        sinks.append(UdpJsonOutput(parse_udp_target(options.udp_json)))
    if options.mavlink:
        from runtime.outputs.link import require_endpoint
        from runtime.outputs.mavlink import GpsOrigin, MavlinkConfig, MavlinkOutput

        origin = GpsOrigin(*options.gps_origin) if options.gps_origin else None
        config = MavlinkConfig(
            require_endpoint(options.mavlink),
            messages=options.mavlink_messages,
            source_system=options.mavlink_sysid,
            gps_origin=origin,
        )
        mavlink = MavlinkOutput(config)
        sinks.append(mavlink)
    return sinks, mavlink


def wait_for_attitude(mavlink: Any, wait_s: float, stop: threading.Event) -> None:
    """Give the flight controller `wait_s` to send ATTITUDE, which levels the start frame."""
    deadline = time.monotonic() + wait_s
    while mavlink.state.attitude is None and time.monotonic() < deadline and not stop.is_set():
        time.sleep(ATTITUDE_POLL_S)


class StopFlag:
    """SIGINT/SIGTERM/SIGHUP set an event instead of raising mid-frame; a second one calls `on_second`."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal_name: str | None = None
        self.on_second: Callable[[], None] | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for number in STOP_SIGNALS:
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def _handle(self, number: int, _frame: Any) -> None:
        if self.event.is_set() and self.on_second is not None:
            self.on_second()
        self.signal_name = self.signal_name or signal.Signals(number).name
        self.event.set()

    def __exit__(self, *exc: object) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)


def run_frames(loop: LiveLoop, source: Any, stop: threading.Event, duration_s: float | None) -> None:
    end = None if duration_s is None else time.monotonic() + duration_s
    for frame in source:
        loop.step(frame)
        if stop.is_set() or (end is not None and time.monotonic() >= end):
            return


def link_label(sink: Any) -> str:
    return "mavlink" if hasattr(sink, "state") else "udp_json"


def print_latency(sinks: list[Any]) -> None:
    for sink in sinks:
        summary = sink.latency.summary()
        label = link_label(sink)
        print(f"{PROGRAM}: {label}: {summary.describe()}", file=sys.stderr)
        if label == "mavlink" and summary.count:
            delay = round(summary.median_ms)
            print(
                f"{PROGRAM}: set ArduPilot VISO_DELAY_MS = {delay} or PX4 EKF2_EV_DELAY = {delay} "
                "(add your camera's exposure-to-driver delay if known)",
                file=sys.stderr,
            )


def make_job(args: argparse.Namespace, frontend_factory: Any) -> SlamJob:
    factory = frontend_factory if frontend_factory is not None else getattr(args, "frontend_factory", None)
    return SlamJob(
        output=Path(args.output),
        model=args.model,
        config=args.config,
        frontend_factory=factory,
        shared=tuple(sys.path[:3]),
    )


def run_live(args: argparse.Namespace, frontend_factory: Callable[[], Any] | str | None = None) -> int:
    """Run the live loop; 0, or 130 after SIGINT (SIGTERM / SIGHUP are normal stops); outputs are always written."""
    options = live_options(args)
    mounting = parse_mounting(options.mount, options.lever_arm)
    output = Path(args.output)
    with StopFlag() as stop:
        # Start the keyframe process first: it loads the model meanwhile; a missing camera below
        # still fails at once (and ends it).
        worker = KeyframeProcess(make_job(args, frontend_factory))
        stop.on_second = worker.shorten
        source = pose_log = None
        sinks: list[Any] = []
        finished = None
        try:
            source = open_live_source(options, args)
            sinks, mavlink = open_sinks(options)
            pose_log = PoseLog(output)
            # Without a scale source, SLAM units (allowed for non-FC consumers or with --allow-unscaled).
            fixed = options.scale if options.scale is not None else (None if options.has_scale_source else 1.0)
            loop = LiveLoop(
                worker,
                sinks,
                mounting,
                MetricScale(fixed=fixed),
                fc_state=(lambda: mavlink.state) if mavlink is not None else None,
                rangefinder_scale=options.rangefinder_scale,
                pose_log=pose_log,
            )
            worker.wait_ready(stop.event)  # the model loads before the camera starts: no stale first frames
            if mavlink is not None:
                wait_for_attitude(mavlink, options.level_wait_s, stop.event)
            start = time.perf_counter()
            run_frames(loop, source, stop.event, options.duration_s)
            wall = time.perf_counter() - start
            source.close()
            summary = live_summary(loop, source, wall, stop.signal_name, worker)
            info = {"wall_seconds": wall, "interrupted": stop.signal_name is not None, "live": summary}
            finished = worker.stop(info)
        finally:
            if source is not None:
                source.close()
            if finished is None:
                worker.abort()  # an error already propagates: no full PGO, no pipeline files
            close_all(sinks)
            if pose_log is not None:
                pose_log.close()
        summary["keyframe_process"] = finished
        summary["links"] = {link_label(sink): dataclasses.asdict(sink.latency.summary()) for sink in sinks}
        summary["pose_log_error"] = pose_log.error
        summary["accuracy"] = evaluate_stream(args, output)
        write_live_summary(summary, output)
    print(
        f"{PROGRAM}: {summary['tracked']} of {summary['frames']} frames tracked ({summary['lost']} lost), "
        f"{summary['tracked_pose_rate_hz']:.1f} Hz tracked, {finished['keyframes']} keyframes, reset_counter "
        f"{summary['reset_counter']} -> {output}/",
        file=sys.stderr,
    )
    print_latency(sinks)
    return EXIT_INTERRUPTED if stop.signal_name == "SIGINT" else 0
