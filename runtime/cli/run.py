"""`vista-edge --tum DIR -o out/`: the main run command on recorded input (live options dispatch to runtime.live).

Parsing imports nothing heavy. `main` checks the arguments first (the config, providers, the
cheap input checks: no input, a recording that does not exist, bad live options), then the
output folder (recorded and live runs: not writable, a file, too little space or an earlier run
fail before any frame is read; without `-o`, a fresh `out/run`, `out/run2`, …: `runtime.cli.output_choice`);
`run(args)` opens the input (a typo fails before the model loads), then the frontend, runs
the pipeline with a progress line and writes the output folder. A stop signal (SIGINT, SIGTERM,
SIGHUP) at any phase ends the frames; the final PGO runs and everything computed is written.
A second signal abandons that PGO; the folder is still written complete (`vista_edge.stop`).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from typing import Any

from runtime.cli.inputs import check_inputs, open_source, provider_choice
from runtime.cli.live_options import add_live_arguments, wants_live
from runtime.cli.output_choice import choose_output, claim_default, release_default
from runtime.cli.provider_options import add_provider_arguments
from runtime.cli.ros_options import add_ros_arguments, check_ros_options
from runtime.cli.run_config import config_origin, config_yaml, named_vocabulary_warning, refused_keys, run_config
from runtime.keyframes.frontend import open_frontend
from runtime.keyframes.run_summary import run_summary
from runtime.onnx.builds import check_single_build
from runtime.viz.options import remove_earlier_recording, viz_options
from vista_edge.errors import InputError, OutputError
from vista_edge.output_folder import prepare_output_folder
from vista_edge.phases import announce
from vista_edge.stop import Abandoned, stop_signals
from vista_edge.versions import add_version_argument, runtime_lines

PROGRAM = "vista-edge"
log = logging.getLogger("vista_edge")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROGRAM,
        description="Run ViSTA-SLAM on recorded input (or live, see the camera options).",
        epilog="Evaluate a trajectory with: vista-edge eval GROUNDTRUTH ESTIMATE; check providers and speed: "
        "vista-edge doctor",
    )
    inputs = parser.add_mutually_exclusive_group()
    inputs.add_argument("--images", metavar="GLOB", help="image files, e.g. 'seq/*.png' (quote it)")
    inputs.add_argument("--video", metavar="FILE", help="a video file (MP4, AVI …)")
    inputs.add_argument("--tum", metavar="DIR", help="a TUM RGB-D sequence folder (rgb.txt)")
    inputs.add_argument("--euroc", metavar="DIR", help="a EuRoC MAV sequence folder (mav0/cam0)")
    add_ros_arguments(parser, inputs)
    parser.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        default=None,
        help="output folder (default: the config's output_dir, else a new one: out/run, out/run2, …)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier run in the output folder")
    parser.add_argument(
        "--config", metavar="PRESET|YAML", default=None, help="default, 7scenes, tumrgbd, live or a YAML file"
    )
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the effective config (preset, YAML, live preset for live options) as YAML and exit",
    )
    parser.add_argument("--model", metavar="DIR", default=None, help="export folder from vista-export (default: tiny)")
    parser.add_argument(
        "--frontend",
        metavar="triton://HOST:PORT",
        default=None,
        help="run the network on a Triton server (vista-edge serve, or a repository from vista-edge triton-repo); "
        "?wire=fp16 halves the bytes; with --model, the local model runs while the server is unreachable",
    )
    add_provider_arguments(parser)
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    parser.add_argument(
        "--log-file",
        metavar="PATH",
        help="also append everything the run prints (warnings, errors, summary) to PATH, timestamped",
    )
    parser.add_argument("--verbose", action="store_true", help="print every pass decision")
    add_live_arguments(parser)
    add_viz_argument(parser)
    add_version_argument(parser, lambda: runtime_lines(PROGRAM))
    return parser


def add_viz_argument(parser: argparse.ArgumentParser) -> None:
    """Declare `--viz` on the run parser (recorded and live runs)."""
    parser.add_argument(
        "--viz",
        action="append",
        default=[],
        metavar="TARGET",
        help="live 3D view with Rerun (repeatable): save:FILE.rrd, web (serve the web viewer from here; "
        "web:HTTP_PORT:GRPC_PORT), connect:HOST:PORT (a running viewer), off (ignore the config's rerun_* keys)",
    )


def configure_logging(verbose: bool, quiet: bool = False) -> None:
    """Warnings of every run, recorded or live, print as `vista-edge: message`; --verbose adds pass decisions.

    The line saying which provider runs each graph prints unless -q."""
    logging.basicConfig(format=f"{PROGRAM}: %(message)s", level=logging.WARNING)  # other libraries stay quiet
    logging.getLogger("vista_edge").setLevel(logging.DEBUG if verbose else logging.WARNING)
    logging.getLogger("vista_edge.providers").setLevel(logging.WARNING if quiet else logging.INFO)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.log_file:
        from runtime.cli.log_file import start_log_file

        start_log_file(args.log_file, list(sys.argv[1:] if argv is None else argv))
    configure_logging(args.verbose, args.quiet)
    config = run_config(args)  # a bad config is one line before anything starts
    output = choose_output(args, config)
    for line in refused_keys(config):
        print(line, file=sys.stderr)
    if args.print_config:
        sys.stdout.write(config_yaml(config, output.path, config_origin(args)))
        return 0
    check_single_build()  # two onnxruntime builds in one environment: one line, before anything starts
    provider_choice(args)  # a typo fails before anything opens
    if args.frontend is not None:
        from runtime.triton.address import parse_address

        parse_address(args.frontend)  # a bad address is one line before anything opens
    check_ros_options(args)  # topic options without a bag: an argument error, before the paths
    check_inputs(args)  # no input, a missing recording, a bad --gps-origin: before the output folder
    vocabulary = named_vocabulary_warning(args, config)
    if vocabulary is not None:
        log.warning(vocabulary)
    args.output = output.path
    # a bad --viz or rerun_* key: one line before anything is created
    viz_options(args.viz, config, args.output, overwrite=args.overwrite)
    output = claim_default(output)  # the default folder is made now: never one an earlier or a parallel run took
    args.output = output.path
    try:
        # again: a rerun_save recording lies in the folder claimed
        viz = viz_options(args.viz, config, args.output, overwrite=args.overwrite)
        announce(PROGRAM, "start")
        claim = prepare_output_folder(output.path, overwrite=args.overwrite, label=output.label)  # held (locked)
    except BaseException:
        release_default(output)
        raise
    try:
        remove_earlier_recording(viz, args.overwrite)
        if args.ros2_bag:
            from runtime.outputs.ros2_bag import check_bag_target

            check_bag_target(args.ros2_bag, overwrite=args.overwrite)  # before the input opens
        from runtime.viz.logger import start_viz

        viewer = start_viz(viz, config.point_conf_thres)  # ports and files open here; None: rerun never imported
        if wants_live(args):
            from runtime.cli.live_config import live_run_config
            from runtime.live.app import run_live

            # the same deferred stop path: the live loop checks the signals itself
            return run_live(live_run_config(args), viz=viewer).exit_code
        return run(args, viewer)
    finally:
        claim.release()
        release_default(output)  # a default folder the run made and never wrote to is not left behind


def run(args: argparse.Namespace, viz: Any = None) -> int:
    """The recorded run; returns 0, or 130 when a SIGINT stopped it."""
    from runtime.cli.progress import ProgressLine
    from runtime.sources.rosbag import input_error
    from runtime.viz.logger import end_viz
    from runtime.viz.recorded import RecordedViz
    from vista_edge.sequence import SequenceRun

    signals = stop_signals()
    config = run_config(args)
    source = open_source(args)
    announce(PROGRAM, "model")
    frontend = open_frontend(args.model, providers=provider_choice(args), remote=args.frontend)
    total = source.expected_frames()
    progress = ProgressLine(total, enabled=not args.quiet)
    shown = RecordedViz(viz) if viz is not None else None
    stamps_ns: dict[int, int] = {}  # frame index -> the source's exact timestamp (the ROS bag's stamps)
    ros = recorded_ros(args, config, stamps_ns)

    def frames() -> Any:
        for frame in source:
            if signals.requested:
                progress.close()
                print(f"{PROGRAM}: {signals.first}: stopping, writing what was computed so far", file=sys.stderr)
                return
            stamps_ns[frame.seq] = frame.timestamp_ns
            yield frame.rgb, frame.timestamp_s

    def on_step(slam: Any, result: Any) -> None:
        if result.frame_index == 0:
            announce(PROGRAM, "frames")
        progress.update(slam, result)
        if shown is not None:
            shown.step(slam, result)
        if ros is not None:
            ros.step(slam, result)

    sequence = SequenceRun(frontend, config, frames, total_frames=total, on_step=on_step)
    start = time.perf_counter()
    try:
        try:
            sequence.process_frames()
        finally:
            source.close()
        progress.close()
        code = finish_run(args, sequence, source, signals, shown, ros, start)
    finally:
        if ros is not None:
            ros.bag.close()  # the bag is complete whatever stopped the run
    if ros is not None and not args.quiet:
        from runtime.outputs.ros2_bag import bag_line

        print(f"{PROGRAM}: {bag_line(ros.bag.path, ros.bag.counts)}", file=sys.stderr)
    end_viz(viz, lambda: signals.requested)  # everything is written: a web viewer may stay up until Ctrl-C
    failure = input_error(source) or (ros.bag.error if ros is not None else None)
    if failure:
        raise failure if isinstance(failure, InputError) else OutputError(failure)
    if getattr(source, "failure", None):  # too many bad frames: written like a stop, then exit 2
        raise InputError(source.failure)
    return code


def recorded_ros(args: argparse.Namespace, config: Any, stamps_ns: dict[int, int]) -> Any:
    """The `--ros2-bag` writer of a recorded run (None without it); the bag is created here."""
    if not getattr(args, "ros2_bag", None):
        return None
    from runtime.outputs.ros2_bag import Ros2Bag
    from runtime.outputs.ros_recorded import RecordedRos
    from runtime.stream.frames import parse_mounting

    mounting = parse_mounting(args.camera_mount, args.camera_lever_arm)
    return RecordedRos(Ros2Bag(args.ros2_bag), mounting, config.point_conf_thres, stamps_ns)


def finish_run(
    args: argparse.Namespace, sequence: Any, source: Any, signals: Any, shown: Any, ros: Any, start: float
) -> int:
    """Final PGO, the output folder, the last lines, the view's and the bag's final map; the exit code."""
    from runtime.sources.recorded import bad_frame_summary
    from vista_edge.outputs import collect_results, write_output_folder

    abandoned = final_pgo(sequence.slam)
    wall = time.perf_counter() - start
    slam = sequence.slam
    summary = run_summary(slam, wall, signals.first is not None, sequence.restarted_in_stride, args.model)
    failure = getattr(source, "failure", None)  # too many bad frames: written like a stop, then exit 2
    summary["stopped_by"] = signals.first or ("too many bad frames" if failure else "end of input")
    summary["final_pgo_abandoned"] = abandoned
    summary["max_view_num_reached_at_frame"] = sequence.cap_frame
    summary.update(bad_frame_summary(source))
    names = source.view_names() if hasattr(source, "view_names") else []
    announce(PROGRAM, "write")
    write_output_folder(collect_results(slam, names, summary), args.output)  # stop signals wait for it
    announce(PROGRAM, "done")
    if not args.quiet:
        stats = slam.stats()
        print(
            f"{PROGRAM}: {stats.keyframes} keyframes of {stats.frames} frames, {stats.loops_accepted} loops, "
            f"{wall:.1f} s{skipped_line(summary['bad_frames'])} -> {args.output}/",
            file=sys.stderr,
        )
        if "remote" in summary:
            from runtime.triton.report import remote_line

            print(f"{PROGRAM}: {remote_line(summary['remote'])}", file=sys.stderr)
    skipped = getattr(source, "skipped_stamps", 0)
    if skipped:
        print(f"{PROGRAM}: warning: {skipped} frames skipped: their header stamp did not grow", file=sys.stderr)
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
            announce(PROGRAM, "final-pgo")
            slam.finish()
    except Abandoned:
        print(f"{PROGRAM}: second stop: final PGO abandoned, writing the poses from before it", file=sys.stderr)
        return True
    return False
