"""`vista-edge --camera … --mavlink …`: the live loop from a camera (or a paced recording) to the links.

A thin app that wires stages: check the options, start the keyframe process (spawned; it
loads the model), open the source (a missing camera fails at once), the sinks, wait for the
model and the flight controller's ATTITUDE, then run the frame loop until the input ends,
`--duration` passes, or SIGINT/SIGTERM/SIGHUP arrives. Then, in this order, so that what is
small and precious reaches the disk first: `live_poses.tum`/`.csv` (appended as they went) are
closed, `live_summary.json` is written, the keyframe process finishes its pipeline (full PGO;
a second signal skips or abandons it) and writes the pipeline's output folder, and
`live_summary.json` is written again with the keyframe side's result. The measured
capture-to-send latency is printed for VISO_DELAY_MS / EKF2_EV_DELAY.

Stops take the same path as a recorded run (`vista_edge.stop`, deferred mode): a signal is
recorded and the loop stops at the next frame (a watcher ends a source that waits for a frame),
the exit code is 130 after SIGINT and 0 after SIGTERM or SIGHUP. Phases (start, model, frames,
final-pgo, write, done) are announced for the fault harness (`vista_edge.phases`); the
keyframe process's final-pgo and write phases are announced here when it reaches them. A
write that fails (disk full) is one error line naming the files, after everything that could
be written was written.

Python callers: `run_live(options_namespace, frontend_factory=callable)` runs the same loop with
any `vista_edge.frontend.Frontend`; the callable is pickled to the keyframe process and called
there.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from runtime.cli.live_options import LiveOptions, live_options
from runtime.keyframes.job import SlamJob
from runtime.keyframes.process import KeyframeProcess
from runtime.live.loop import LiveLoop
from runtime.live.summary import evaluate_stream, live_summary, stop_reason, write_live_summary
from runtime.outputs.sample import close_all
from runtime.sources.rosbag import input_error
from runtime.stream.frames import parse_mounting
from runtime.stream.pose_log import PoseLog
from runtime.stream.scale import MetricScale
from vista_edge.errors import ConfigError, KeyframeProcessError, OutputError
from vista_edge.phases import announce
from vista_edge.staging import remove_stale_staging
from vista_edge.stop import StopSignals, stop_signals

PROGRAM = "vista-edge"
ATTITUDE_POLL_S = 0.05
STOP_POLL_S = 0.05


def open_live_source(options: LiveOptions, args: argparse.Namespace) -> Any:
    """The camera, or the recording wrapped in realtime pacing."""
    if options.is_oak:
        from runtime.sources.depthai_source import DepthAISource, OakRequest

        return DepthAISource(OakRequest(options.width, options.height, options.fps, depth=options.oak_depth))
    if options.camera is not None:
        from runtime.sources.v4l2 import CameraRequest, V4L2Source

        return V4L2Source(CameraRequest(options.camera, options.width, options.height, options.fps))
    from runtime.cli.inputs import open_source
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


def wait_for_attitude(mavlink: Any, wait_s: float, stopped: Callable[[], bool]) -> None:
    """Give the flight controller `wait_s` to send ATTITUDE, which levels the start frame."""
    deadline = time.monotonic() + wait_s
    while mavlink.state.attitude is None and time.monotonic() < deadline and not stopped():
        time.sleep(ATTITUDE_POLL_S)


def close_on_stop(source: Any, signals: StopSignals, done: threading.Event) -> threading.Thread:
    """A thread that closes `source` when a stop is requested: a camera that sends no frame (unplugged,
    reconnecting) must not keep the loop from stopping."""

    def watch() -> None:
        while not done.wait(STOP_POLL_S):
            if signals.requested:
                source.close()
                return

    thread = threading.Thread(target=watch, name="live-stop-watch", daemon=True)
    thread.start()
    return thread


def run_frames(
    loop: LiveLoop, source: Any, signals: StopSignals, duration_s: float | None, viz: Any = None
) -> KeyframeProcessError | None:
    """Step every frame until the source ends, `duration_s` passes or a stop is requested.

    A keyframe process that dies ends the loop too, returned rather than raised: the poses
    streamed so far and the summary must still reach the disk. `viz` (a `runtime.viz.live.LiveViz`)
    gets every frame after its step.
    """
    end = None if duration_s is None else time.monotonic() + duration_s
    if signals.requested:
        return None
    for frame in source:
        try:
            sample = loop.step(frame)
        except KeyframeProcessError as died:
            return died
        if viz is not None:
            viz.frame(frame, sample, loop)
        if loop.stats.frames == 1:
            announce(PROGRAM, "frames")
        if signals.requested or (end is not None and time.monotonic() >= end):
            return None
    return None


def link_label(sink: Any) -> str:
    return getattr(sink, "label", "mavlink" if hasattr(sink, "state") else "udp_json")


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


def make_job(args: argparse.Namespace, frontend_factory: Any, viz: bool = False) -> SlamJob:
    factory = frontend_factory if frontend_factory is not None else getattr(args, "frontend_factory", None)
    if getattr(args, "frontend", None) is not None:
        if factory is not None:
            raise ConfigError("--frontend and --frontend-factory both name the network: keep one")
        from runtime.cli.inputs import provider_choice
        from runtime.triton.resilient import open_remote

        factory = functools.partial(open_remote, args.frontend, args.model, None, provider_choice(args))
    return SlamJob(
        output=Path(args.output),
        model=args.model,
        config=args.config,
        frontend_factory=factory,  # its module is importable there: a spawned child gets our sys.path
        providers=provider_choice(args),
        viz=viz,
    )


def run_live(args: argparse.Namespace, frontend_factory: Callable[[], Any] | str | None = None, viz: Any = None) -> int:
    """Run the live loop; 0, or 130 after SIGINT (SIGTERM / SIGHUP are normal stops); outputs are always written.

    `viz`: a started `runtime.viz.logger.VizLogger` (--viz), fed off the frame loop."""
    signals = stop_signals()
    options = live_options(args)
    mounting = parse_mounting(options.mount, options.lever_arm)
    output = Path(args.output)
    # Start the keyframe process first: it loads the model meanwhile; a missing camera below
    # still fails at once (and ends it). The view and the ROS output need the snapshots' detail.
    detail = viz is not None or bool(getattr(args, "ros2_bag", None))
    worker = KeyframeProcess(make_job(args, frontend_factory, viz=detail))
    shown = None
    if viz is not None:
        from runtime.viz.live import LiveViz

        shown = LiveViz(viz)
    announce(PROGRAM, "model")
    source = pose_log = ros = None
    sinks: list[Any] = []
    finished = None
    watching = threading.Event()
    try:
        source = open_live_source(options, args)
        sinks, mavlink = open_sinks(options)
        ros = open_live_ros(args, mounting)  # beside the sinks; its target was checked before anything started
        if ros is not None:
            sinks.append(ros)
        worker.wait_ready(lambda: signals.requested)  # the model loads before the camera starts
        pose_log = PoseLog(output)
        # Without a scale source, SLAM units (allowed for non-FC consumers or with --allow-unscaled).
        fixed = options.scale if options.scale is not None else (None if options.has_scale_source else 1.0)
        keyframes = worker if shown is None else shown.watch(worker)
        loop = LiveLoop(
            keyframes if ros is None else ros.watch(keyframes),
            sinks,
            mounting,
            MetricScale(fixed=fixed),
            fc_state=(lambda: mavlink.state) if mavlink is not None else None,
            rangefinder_scale=options.rangefinder_scale,
            pose_log=pose_log,
        )
        if ros is not None:
            ros.follow(lambda: (loop.local_frame, loop.metric.value))  # the odometry's map, once tracking set it
        if mavlink is not None:
            wait_for_attitude(mavlink, options.level_wait_s, lambda: signals.requested)
        close_on_stop(source, signals, watching)
        start = time.perf_counter()
        died = run_frames(loop, source, signals, options.duration_s, shown)
        wall = time.perf_counter() - start
        watching.set()
        source.close()
        if signals.requested:
            print(f"{PROGRAM}: {signals.first}: stopping, writing what was computed so far", file=sys.stderr)
        pose_log.close()  # the live poses reach the disk before the pipeline's large files
        if ros is not None:
            ros.close()  # so does the ROS 2 bag, complete
        summary = live_summary(loop, source, wall, stop_reason(signals.first, source, died), worker)
        info = {"wall_seconds": wall, "interrupted": signals.first is not None, "live": dict(summary)}
        summary.update(keyframe_process=None, final_pgo_abandoned=None, pipeline_write_error=None, loop_retrieval=None)
        summary["links"] = link_summaries(sinks)
        summary["pose_log_error"] = pose_log.error
        summary["accuracy"] = None
        summary["keyframe_process_error"] = None if died is None else str(died)
        summary["ros2_bag"] = None if ros is None else ros.report()
        early_error = try_write_summary(summary, output)  # kept if the disk is full after the pipeline
        if died is not None:
            raise died
        try:
            finished = worker.stop(
                info,
                on_phase=lambda name: announce(PROGRAM, name),
                shorten_when=lambda: len(signals.received) >= 2,
            )
        except KeyframeProcessError as late:  # died in its final PGO or write: the summary says so
            summary["keyframe_process_error"] = str(late)
            try_write_summary(summary, output)
            raise
    finally:
        watching.set()
        if source is not None:
            source.close()
        if finished is None:
            worker.abort()  # an error already propagates: no full PGO, no pipeline files
        remove_stale_staging(output)  # what a killed keyframe process left beside the folder
        close_all(sinks)
        if ros is not None and ros not in sinks:
            ros.close()
        if pose_log is not None:
            pose_log.close()
    if finished["final_pgo_abandoned"]:
        print(f"{PROGRAM}: second stop: final PGO abandoned, writing the poses from before it", file=sys.stderr)
    summary["keyframe_process"] = finished
    summary["final_pgo_abandoned"] = finished["final_pgo_abandoned"]
    summary["pipeline_write_error"] = finished["write_error"]
    summary["loop_retrieval"] = finished["loop_retrieval"]  # dbow (which vocabulary) or tokens
    summary["links"] = link_summaries(sinks)
    summary["accuracy"] = evaluate_stream(args, output)
    summary_error = try_write_summary(summary, output)
    if summary_error is not None and early_error is None:
        summary_error += " (the one written before the pipeline files is kept)"
    announce(PROGRAM, "done")
    print(
        f"{PROGRAM}: {summary['tracked']} of {summary['frames']} frames tracked ({summary['lost']} lost), "
        f"{summary['tracked_pose_rate_hz']:.1f} Hz tracked, {finished['keyframes']} keyframes, reset_counter "
        f"{summary['reset_counter']} -> {output}/",
        file=sys.stderr,
    )
    print_latency(sinks)
    if ros is not None:
        from runtime.outputs.ros2_bag import bag_line

        print(f"{PROGRAM}: {bag_line(Path(args.ros2_bag), ros.writer.counts)}", file=sys.stderr)
    if viz is not None:
        from runtime.viz.logger import end_viz

        end_viz(viz, lambda: signals.requested)  # a web viewer may stay up until Ctrl-C
    broken = input_error(source)  # a bag that broke off: its frames ended there, everything is written
    endings = (pose_log_failure(pose_log), finished["write_error"], summary_error, getattr(source, "failure", None))
    failures = [text for text in endings if text]
    if ros is not None and ros.writer.error:
        failures.append(ros.writer.error)
    if failures:
        raise OutputError("; ".join([str(broken)] * (broken is not None) + failures))
    if broken is not None:
        raise broken
    return signals.exit_code


def open_live_ros(args: argparse.Namespace, mounting: Any) -> Any:
    """The `--ros2-bag` sink of a live run (None without it): odometry, tf, clouds, keyframe poses."""
    if not getattr(args, "ros2_bag", None):
        return None
    from runtime.cli.run_config import run_config
    from runtime.outputs.ros2_bag import QueuedBag, Ros2Bag
    from runtime.outputs.ros_live import LiveRos

    return LiveRos(QueuedBag(Ros2Bag(args.ros2_bag)), mounting, run_config(args).point_conf_thres)


def link_summaries(sinks: list[Any]) -> dict:
    return {link_label(sink): dataclasses.asdict(sink.latency.summary()) for sink in sinks}


def try_write_summary(summary: dict, output: Path) -> str | None:
    """Write `live_summary.json`; the error text instead of raising (the run still has files to write)."""
    try:
        write_live_summary(summary, output)
    except OutputError as err:
        return str(err)
    return None


def pose_log_failure(pose_log: PoseLog) -> str | None:
    if pose_log.error is None:
        return None
    return f"{pose_log.error}: {pose_log.lines_missing} pose lines missing, the files hold whole lines up to then"
