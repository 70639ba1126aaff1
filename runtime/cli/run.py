"""`vista-edge --tum DIR -o out/`: the main run command on recorded input (live options dispatch to runtime.live).

Parsing imports nothing heavy. `main` checks the arguments first (the config, providers, the
cheap input checks: no input, a recording that does not exist, bad live options), then the
output folder (recorded and live runs: not writable, a file, too little space or an earlier run
fail before any frame is read; without `-o`, a fresh `out/run`, `out/run2`, …: `runtime.cli.output_choice`);
`runtime.recorded.run.run_recorded` then opens the input (a typo fails before the model loads), the
frontend, runs the pipeline with a progress line and writes the output folder. A stop signal (SIGINT, SIGTERM,
SIGHUP) at any phase ends the frames; the final PGO runs and everything computed is written.
A second signal abandons that PGO; the folder is still written complete (`vista_edge.stop`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from runtime.cli.inputs import check_inputs, provider_choice, recording_of
from runtime.cli.live_options import add_live_arguments, wants_live
from runtime.cli.output_choice import choose_output, claim_default, release_default
from runtime.cli.provider_options import add_provider_arguments
from runtime.cli.ros_options import add_ros_arguments, check_ros_options
from runtime.cli.run_config import config_origin, config_yaml, named_vocabulary_warning, refused_keys, run_config
from runtime.onnx.builds import check_single_build
from runtime.viz.options import remove_earlier_recording, viz_options
from vista_edge.output_folder import prepare_output_folder
from vista_edge.phases import announce
from vista_edge.program import PROGRAM
from vista_edge.versions import add_version_argument, runtime_lines

log = logging.getLogger(__name__)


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
    """--verbose adds every pass decision to the run's lines (`vista_edge.program`); the line saying
    which provider runs each graph prints unless -q."""
    logging.getLogger("vista_edge").setLevel(logging.DEBUG if verbose else logging.INFO)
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
        log.info(line)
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
        announce("start")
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
        from runtime.recorded.run import run_recorded

        return run_recorded(recorded_run_config(args, config), viewer)
    finally:
        claim.release()
        release_default(output)  # a default folder the run made and never wrote to is not left behind


def recorded_run_config(args: argparse.Namespace, config: Any) -> Any:
    """The checked arguments of a recorded run as a frozen `runtime.recorded.config.RecordedRunConfig`
    (its input was checked by `check_inputs`)."""
    from runtime.recorded.config import RecordedRunConfig
    from runtime.stream.frames import parse_mounting

    ros2_bag = getattr(args, "ros2_bag", None)
    return RecordedRunConfig(
        recording=recording_of(args),
        output=Path(args.output),
        slam_config=config,
        model=args.model,
        providers=provider_choice(args),
        remote=args.frontend,
        quiet=args.quiet,
        ros2_bag=Path(ros2_bag) if ros2_bag else None,
        mounting=parse_mounting(args.camera_mount, args.camera_lever_arm),
    )
