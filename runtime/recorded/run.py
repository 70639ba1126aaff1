"""The recorded run: a recording through the pipeline, with a progress line, to the output folder.

Built from a frozen `RecordedRunConfig` (`runtime.cli.run` makes one from its arguments). A stop
signal (SIGINT, SIGTERM, SIGHUP) at any phase ends the frames; the final PGO runs and everything
computed is written. A second signal abandons that PGO; the folder is still written complete
(`vista_edge.stop`). Too many bad frames are written like a stop, then exit 2.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from runtime.keyframes.frontend import open_frontend
from runtime.keyframes.run_summary import run_summary
from runtime.recorded.config import RecordedRunConfig
from runtime.recorded.progress import ProgressLine
from runtime.sources.recording import open_recording
from vista_edge.errors import InputError, OutputError
from vista_edge.phases import announce
from vista_edge.stop import Abandoned, stop_signals

log = logging.getLogger(__name__)


def run_recorded(config: RecordedRunConfig, viz: Any = None) -> int:
    """The recorded run; returns 0, or 130 when a SIGINT stopped it.

    `viz`: a started `runtime.viz.logger.VizLogger` (--viz)."""
    from runtime.viz.logger import end_viz
    from runtime.viz.recorded import RecordedViz
    from vista_edge.sequence import SequenceRun

    signals = stop_signals()
    source = open_recording(config.recording)
    announce("model")
    frontend = open_frontend(config.model, providers=config.providers, remote=config.remote)
    total = source.expected_frames()
    progress = ProgressLine(total, enabled=not config.quiet)
    shown = RecordedViz(viz) if viz is not None else None
    stamps_ns: dict[int, int] = {}  # frame index -> the source's exact timestamp (the ROS bag's stamps)
    ros = recorded_ros(config, stamps_ns)

    def frames() -> Any:
        for frame in source:
            if signals.requested:
                progress.close()
                log.info(f"{signals.first}: stopping, writing what was computed so far")
                return
            stamps_ns[frame.seq] = frame.timestamp_ns
            yield frame.rgb, frame.timestamp_s

    def on_step(slam: Any, result: Any) -> None:
        if result.frame_index == 0:
            announce("frames")
        progress.update(slam, result)
        if shown is not None:
            shown.step(slam, result)
        if ros is not None:
            ros.step(slam, result)

    sequence = SequenceRun(frontend, config.slam_config, frames, total_frames=total, on_step=on_step)
    start = time.perf_counter()
    try:
        try:
            sequence.process_frames()
        finally:
            source.close()
        progress.close()
        code = finish_run(config, sequence, source, signals, shown, ros, start)
    finally:
        if ros is not None:
            ros.bag.close()  # the bag is complete whatever stopped the run
    if ros is not None and not config.quiet:
        from runtime.outputs.ros2_bag import bag_line

        log.info("%s", bag_line(ros.bag.path, ros.bag.counts))
    end_viz(viz, lambda: signals.requested)  # everything is written: a web viewer may stay up until Ctrl-C
    raise_failures(source, ros)
    return code


def raise_failures(source: Any, ros: Any) -> None:
    """After everything is written: a bag that broke off, a ROS 2 bag that failed, too many bad frames."""
    from runtime.sources.rosbag import input_error

    failure = input_error(source) or (ros.bag.error if ros is not None else None)
    if failure:
        raise failure if isinstance(failure, InputError) else OutputError(failure)
    if getattr(source, "failure", None):  # too many bad frames: written like a stop, then exit 2
        raise InputError(source.failure)


def recorded_ros(config: RecordedRunConfig, stamps_ns: dict[int, int]) -> Any:
    """The `--ros2-bag` writer of a recorded run (None without it); the bag is created here."""
    if config.ros2_bag is None:
        return None
    from runtime.outputs.ros2_bag import Ros2Bag
    from runtime.outputs.ros_recorded import RecordedRos

    return RecordedRos(Ros2Bag(config.ros2_bag), config.mounting, config.slam_config.point_conf_thres, stamps_ns)


def finish_run(
    config: RecordedRunConfig, sequence: Any, source: Any, signals: Any, shown: Any, ros: Any, start: float
) -> int:
    """Final PGO, the output folder, the last lines, the view's and the bag's final map; the exit code."""
    from runtime.sources.recorded import bad_frame_summary
    from vista_edge.outputs import collect_results, write_output_folder

    abandoned = final_pgo(sequence.slam)
    wall = time.perf_counter() - start
    slam = sequence.slam
    summary = run_summary(slam, wall, signals.first is not None, sequence.restarted_in_stride, config.model)
    failure = getattr(source, "failure", None)  # too many bad frames: written like a stop, then exit 2
    summary["stopped_by"] = signals.first or ("too many bad frames" if failure else "end of input")
    summary["final_pgo_abandoned"] = abandoned
    summary["max_view_num_reached_at_frame"] = sequence.cap_frame
    summary.update(bad_frame_summary(source))
    names = source.view_names() if hasattr(source, "view_names") else []
    announce("write")
    write_output_folder(collect_results(slam, names, summary), config.output)  # stop signals wait for it
    announce("done")
    if not config.quiet:
        stats = slam.stats()
        log.info(
            f"{stats.keyframes} keyframes of {stats.frames} frames, {stats.loops_accepted} loops, "
            f"{wall:.1f} s{skipped_line(summary['bad_frames'])} -> {config.output}/"
        )
        if "remote" in summary:
            from runtime.triton.report import remote_line

            log.info("%s", remote_line(summary["remote"]))
    skipped = getattr(source, "skipped_stamps", 0)
    if skipped:
        log.warning(f"{skipped} frames skipped: their header stamp did not grow")
    if ros is not None:
        ros.finish(slam)  # the optimised poses and the final map, once the outputs are safe
    if shown is not None:
        shown.finish(slam)  # the view's map snaps to the final poses, once the outputs are safe
    return signals.exit_code


def skipped_line(bad_frames: int) -> str:
    """`, N bad frames skipped` for the final line, or nothing."""
    return f", {bad_frames} bad frame{'s' * (bad_frames != 1)} skipped" if bad_frames else ""


def final_pgo(slam: Any) -> bool:
    """The full PGO at the end; True when a second stop signal abandoned it (poses as before it)."""
    try:
        with stop_signals().abandonable():
            announce("final-pgo")
            slam.finish()
    except Abandoned:
        log.info("second stop: final PGO abandoned, writing the poses from before it")
        return True
    return False
