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
final-pgo, write, done) are announced to a watcher (`vista_edge.phases`, the fault harness); the
keyframe process's final-pgo and write phases reach it here while one watches. A
write that fails (disk full) is one error line naming the files, after everything that could
be written was written.

Python callers build a `runtime.live.config.LiveRunConfig` (from a command line:
`runtime.cli.live_config.live_run_config`) and call `run_live(config)`; its `frontend_factory`
(any `vista_edge.frontend.Frontend` factory) is pickled to the keyframe process and called there.
Watchers (the live view, the ROS 2 bag) subscribe to the frame loop's `LiveEvents`.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from runtime.keyframes.job import FinishRequest, SlamJob
from runtime.keyframes.process import KeyframeProcess
from runtime.live.config import LiveOptions, LiveRunConfig
from runtime.live.events import LiveEvents
from runtime.live.loop import LiveLoop
from runtime.live.summary import LiveSummary, LiveSummaryFile, evaluate_stream, frame_loop_counts, stop_reason
from runtime.sources.rosbag import input_error
from runtime.stream.pose_log import PoseLog
from runtime.stream.sample import close_all
from runtime.stream.scale import MetricScale
from vista_edge.errors import KeyframeProcessError, OutputError
from vista_edge.phases import announce, watcher
from vista_edge.staging import remove_stale_staging
from vista_edge.stop import StopSignals, stop_signals

log = logging.getLogger(__name__)
ATTITUDE_POLL_S = 0.05
STOP_POLL_S = 0.05


@dataclass(frozen=True)
class LiveResult:
    """How a live run ended: its exit code (0, or 130 after SIGINT) and what `live_summary.json` holds."""

    exit_code: int
    summary: LiveSummary


def slam_job(config: LiveRunConfig) -> SlamJob:
    """The keyframe process's job: picklable, it crosses the spawn (its factory's module is importable
    there: a spawned child gets our sys.path)."""
    return SlamJob(
        output=config.output,
        model=config.model,
        config=config.pipeline_config,
        frontend_factory=config.frontend_factory,
        providers=config.providers,
        remote=config.remote,
    )


def open_live_source(config: LiveRunConfig) -> Any:
    """The camera, or the recording wrapped in realtime pacing."""
    options = config.options
    if options.is_oak:
        from runtime.sources.depthai_source import DepthAISource, OakRequest

        return DepthAISource(OakRequest(options.width, options.height, options.fps, depth=options.oak_depth))
    if options.camera is not None:
        from runtime.sources.v4l2 import CameraRequest, V4L2Source

        return V4L2Source(CameraRequest(options.camera, options.width, options.height, options.fps))
    from runtime.sources.realtime import RealtimeSource
    from runtime.sources.recording import open_recording

    return RealtimeSource(open_recording(config.recording), speed=options.realtime_speed)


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


def open_live_ros(config: LiveRunConfig) -> Any:
    """The `--ros2-bag` sink of a live run (None without it): odometry, tf, clouds, keyframe poses."""
    if config.ros2_bag is None:
        return None
    from runtime.outputs.ros2_bag import QueuedBag, Ros2Bag
    from runtime.outputs.ros_live import LiveRos

    return LiveRos(QueuedBag(Ros2Bag(config.ros2_bag)), config.mounting, config.point_conf_thres)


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
    loop: LiveLoop, source: Any, signals: StopSignals, duration_s: float | None
) -> KeyframeProcessError | None:
    """Step every frame until the source ends, `duration_s` passes or a stop is requested.

    A keyframe process that dies ends the loop too, returned rather than raised: the poses
    streamed so far and the summary must still reach the disk.
    """
    end = None if duration_s is None else time.monotonic() + duration_s
    if signals.requested:
        return None
    for frame in source:
        try:
            loop.step(frame)
        except KeyframeProcessError as died:
            return died
        if loop.stats.frames == 1:
            announce("frames")
        if signals.requested or (end is not None and time.monotonic() >= end):
            return None
    return None


class LiveRun:
    """The stages of one live run: opened in order (`open`), flown (`fly`), closed whatever happened."""

    def __init__(self, config: LiveRunConfig, worker: KeyframeProcess, signals: StopSignals) -> None:
        self.config = config
        self.worker = worker
        self.signals = signals
        self.events = LiveEvents()
        self.summary_file = LiveSummaryFile(config.output)
        self.source: Any = None
        self.sinks: list[Any] = []
        self.ros: Any = None
        self.pose_log: PoseLog | None = None
        self.finished = False
        self._watching = threading.Event()

    def open(self) -> LiveLoop:
        """Source, sinks and pose log, once the model is loaded; the loop levelled by the FC if it has one."""
        config, options = self.config, self.config.options
        self.source = open_live_source(config)
        self.sinks, mavlink = open_sinks(options)
        self.ros = open_live_ros(config)  # beside the sinks; its target was checked before anything started
        if self.ros is not None:
            self.sinks.append(self.ros)
            self.ros.subscribe(self.events)
        self.worker.wait_ready(lambda: self.signals.requested)  # the model loads before the camera starts
        self.pose_log = PoseLog(config.output)
        # Without a scale source, SLAM units (allowed for non-FC consumers or with --allow-unscaled).
        fixed = options.scale if options.scale is not None else (None if options.has_scale_source else 1.0)
        loop = LiveLoop(
            self.worker,
            self.sinks,
            config.mounting,
            MetricScale(fixed=fixed),
            fc_state=(lambda: mavlink.state) if mavlink is not None else None,
            rangefinder_scale=options.rangefinder_scale,
            pose_log=self.pose_log,
            events=self.events,
        )
        if self.ros is not None:
            self.ros.follow(lambda: (loop.local_frame, loop.metric.value))  # the odometry's map, once tracking set it
        if mavlink is not None:
            wait_for_attitude(mavlink, options.level_wait_s, lambda: self.signals.requested)
        return loop

    def fly(self, loop: LiveLoop) -> LiveSummary:
        """The frames until a stop; then the small, precious files first, then the keyframe side's finish."""
        close_on_stop(self.source, self.signals, self._watching)
        start = time.perf_counter()
        died = run_frames(loop, self.source, self.signals, self.config.options.duration_s)
        wall = time.perf_counter() - start
        self._watching.set()
        self.source.close()
        if self.signals.requested:
            log.info(f"{self.signals.first}: stopping, writing what was computed so far")
        self.pose_log.close()  # the live poses reach the disk before the pipeline's large files
        if self.ros is not None:
            self.ros.close()  # so does the ROS 2 bag, complete
        stopped_by = stop_reason(self.signals.first, self.source, died)
        summary = LiveSummary(
            frame_loop_counts(loop, self.source, wall, stopped_by, self.worker.sent),
            link_summaries(self.sinks),
            pose_log_error=self.pose_log.error,
            keyframe_process_error=None if died is None else str(died),
            ros2_bag=None if self.ros is None else self.ros.report(),
        )
        self.summary_file.write(summary)  # kept if the disk is full after the pipeline
        if died is not None:
            raise died
        request = FinishRequest(wall, self.signals.first is not None, summary.loop["stopped_by"])
        try:
            summary.keyframes = self.worker.stop(
                request,
                on_phase=watcher(),  # None unless watched: then no round trip per phase
                shorten_when=lambda: len(self.signals.received) >= 2,
            )
        except KeyframeProcessError as late:  # died in its final PGO or write: the summary says so
            summary.keyframe_process_error = str(late)
            self.summary_file.write(summary)
            raise
        self.finished = True
        return summary

    def close(self) -> None:
        """Whatever happened: the source, the sinks and the pose log closed, the keyframe process ended."""
        self._watching.set()
        if self.source is not None:
            self.source.close()
        if not self.finished:
            self.worker.abort()  # an error already propagates: no full PGO, no pipeline files
        remove_stale_staging(self.config.output)  # what a killed keyframe process left beside the folder
        close_all(self.sinks)  # the ROS 2 bag is one of them
        if self.pose_log is not None:
            self.pose_log.close()

    def complete(self, summary: LiveSummary) -> str | None:
        """The final `live_summary.json`, with the links' latencies and the accuracy; its error line."""
        result = summary.keyframes
        if result is not None and result.final_pgo_abandoned:
            log.info("second stop: final PGO abandoned, writing the poses from before it")
        summary.links = link_summaries(self.sinks)
        summary.accuracy = evaluate_stream(self.config.recording, self.config.output)
        error = self.summary_file.write(summary)
        if error is not None and self.summary_file.written:  # a failed write leaves the earlier version
            error += " (the one written before the pipeline files is kept)"
        return error

    def report(self, summary: LiveSummary) -> None:
        """The closing lines: counts, the measured latency for the EKF's delay, the ROS 2 bag."""
        counts, keyframes = summary.loop, summary.keyframes.keyframes if summary.keyframes else 0
        log.info(
            f"{counts['tracked']} of {counts['frames']} frames tracked ({counts['lost']} lost), "
            f"{counts['tracked_pose_rate_hz']:.1f} Hz tracked, {keyframes} keyframes, reset_counter "
            f"{counts['reset_counter']} -> {self.config.output}/"
        )
        print_latency(self.sinks)
        if self.ros is not None:
            from runtime.outputs.ros2_bag import bag_line

            log.info("%s", bag_line(self.config.ros2_bag, self.ros.writer.counts))

    def failures(self, summary: LiveSummary, summary_error: str | None) -> None:
        """Raise what went wrong after the frames: one line naming every file that could not be written."""
        broken = input_error(self.source)  # a bag that broke off: its frames ended there, everything is written
        write_error = summary.keyframes.write_error if summary.keyframes else None
        endings = (pose_log_failure(self.pose_log), write_error, summary_error, getattr(self.source, "failure", None))
        failures = [text for text in endings if text]
        if self.ros is not None and self.ros.writer.error:
            failures.append(self.ros.writer.error)
        if failures:
            raise OutputError("; ".join([str(broken)] * (broken is not None) + failures))
        if broken is not None:
            raise broken


def run_live(config: LiveRunConfig, viz: Any = None) -> LiveResult:
    """Run the live loop; outputs are always written (SIGTERM / SIGHUP are normal stops).

    `viz`: a started `runtime.viz.logger.VizLogger` (--viz); it subscribes to the loop's events."""
    signals = stop_signals()
    # The keyframe process first: it loads the model meanwhile; a missing camera still fails at once (and ends it).
    run = LiveRun(config, KeyframeProcess(slam_job(config)), signals)
    if viz is not None:
        from runtime.viz.live import LiveViz

        LiveViz(viz).subscribe(run.events)
    announce("model")
    try:
        summary = run.fly(run.open())
    finally:
        run.close()
    summary_error = run.complete(summary)
    announce("done")
    run.report(summary)
    if viz is not None:
        from runtime.viz.logger import end_viz

        end_viz(viz, lambda: signals.requested)  # a web viewer may stay up until Ctrl-C
    run.failures(summary, summary_error)
    return LiveResult(signals.exit_code, summary)


def print_latency(sinks: list[Any]) -> None:
    for sink in sinks:
        summary = sink.latency.summary()
        label = sink.label
        log.info(f"{label}: {summary.describe()}")
        if label == "mavlink" and summary.count:
            delay = round(summary.median_ms)
            log.info(
                f"set ArduPilot VISO_DELAY_MS = {delay} or PX4 EKF2_EV_DELAY = {delay} "
                "(add your camera's exposure-to-driver delay if known)"
            )


def link_summaries(sinks: list[Any]) -> dict:
    return {sink.label: dataclasses.asdict(sink.latency.summary()) for sink in sinks}


def pose_log_failure(pose_log: PoseLog) -> str | None:
    if pose_log.error is None:
        return None
    return f"{pose_log.error}: {pose_log.lines_missing} pose lines missing, the files hold whole lines up to then"
