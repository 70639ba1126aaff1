"""`vista-edge --tum DIR -o out/`: the main run command on recorded input (live options dispatch to runtime.live).

Parsing imports nothing heavy; `run(args)` opens the input first (a typo fails before the
model loads), then the frontend, runs the pipeline with a progress line, and writes the
output folder — also after Ctrl-C, with everything computed so far.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from runtime.live.options import add_live_arguments, wants_live
from vista_edge.entry import EXIT_INTERRUPTED
from vista_edge.errors import InputError

PROGRAM = "vista-edge"
REPO_MODELS = Path(__file__).resolve().parents[1] / "models"
DEFAULT_MODEL = REPO_MODELS / "tiny"
log = logging.getLogger("vista_edge")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROGRAM,
        description="Run ViSTA-SLAM on recorded input (or live, see the camera options).",
        epilog="Evaluate a trajectory with: vista-edge eval EST GT",
    )
    inputs = parser.add_mutually_exclusive_group()
    inputs.add_argument("--images", metavar="GLOB", help="image files, e.g. 'seq/*.png' (quote it)")
    inputs.add_argument("--video", metavar="FILE", help="a video file (MP4, AVI …)")
    inputs.add_argument("--tum", metavar="DIR", help="a TUM RGB-D sequence folder (rgb.txt)")
    inputs.add_argument("--euroc", metavar="DIR", help="a EuRoC MAV sequence folder (mav0/cam0)")
    parser.add_argument("-o", "--output", metavar="DIR", default="out", help="output folder (default: out)")
    parser.add_argument(
        "--config", metavar="PRESET|YAML", default=None, help="default, 7scenes, tumrgbd, live or a YAML file"
    )
    parser.add_argument("--model", metavar="DIR", default=None, help="export folder from vista-export (default: tiny)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    parser.add_argument("--verbose", action="store_true", help="print every pass decision")
    add_live_arguments(parser)
    return parser


def configure_logging(verbose: bool) -> None:
    """Warnings of every run, recorded or live, print as `vista-edge: message`; --verbose adds pass decisions."""
    logging.basicConfig(format=f"{PROGRAM}: %(message)s", level=logging.WARNING)  # other libraries stay quiet
    logging.getLogger("vista_edge").setLevel(logging.DEBUG if verbose else logging.WARNING)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    if wants_live(args):
        from runtime.live.app import run_live

        return run_live(args)
    return run(args)


def open_source(args: argparse.Namespace) -> Any:
    """The recorded FrameSource the arguments name."""
    from runtime.sources import recorded

    if args.images:
        return recorded.open_images(args.images)
    if args.video:
        return recorded.VideoSource(args.video)
    if args.tum:
        return recorded.open_tum(args.tum)
    if args.euroc:
        return recorded.open_euroc(args.euroc)
    raise InputError("no input given: use --images GLOB, --video FILE, --tum DIR or --euroc DIR (or a camera option)")


def open_frontend(model: str | None, threads: int | None = None) -> Any:
    """The ONNX frontend of `model`, or the bundled tiny model with a warning."""
    from runtime.frontend import OnnxFrontend

    if model is None:
        print(
            f"{PROGRAM}: warning: no --model given, using the bundled tiny random model: its poses mean nothing; "
            "export a real checkpoint with vista-export and pass --model DIR",
            file=sys.stderr,
        )
        model = str(DEFAULT_MODEL)
    return OnnxFrontend(model, threads=threads)


def run(args: argparse.Namespace) -> int:
    from runtime.progress import ProgressLine
    from vista_edge.config import load_config
    from vista_edge.outputs import collect_results, write_output_folder
    from vista_edge.sequence import SequenceRun

    config = load_config(args.config, {"verbose": True} if args.verbose else None)
    source = open_source(args)
    frontend = open_frontend(args.model)
    total = source.expected_frames()
    progress = ProgressLine(total, enabled=not args.quiet)

    def frames() -> Any:
        return ((frame.rgb, frame.timestamp_s) for frame in source)

    sequence = SequenceRun(frontend, config, frames, total_frames=total, on_step=progress.update)
    start = time.perf_counter()
    interrupted = False
    try:
        sequence.run()
    except KeyboardInterrupt:
        interrupted = True
        progress.close()
        print(f"{PROGRAM}: interrupted: optimising and writing what was computed so far", file=sys.stderr)
        sequence.slam.finish()
    finally:
        source.close()
    progress.close()
    slam = sequence.slam
    wall = time.perf_counter() - start
    summary = run_summary(slam, wall, interrupted, sequence.restarted_in_stride, args)
    names = source.view_names() if hasattr(source, "view_names") else []
    write_output_folder(collect_results(slam, names, summary), args.output)
    if not args.quiet:
        stats = slam.stats()
        print(
            f"{PROGRAM}: {stats.keyframes} keyframes of {stats.frames} frames, {stats.loops_accepted} loops, "
            f"{wall:.1f} s -> {args.output}/",
            file=sys.stderr,
        )
    return EXIT_INTERRUPTED if interrupted else 0


def run_summary(slam: Any, wall: float, interrupted: bool, restarted: bool, args: argparse.Namespace) -> dict:
    """summary.json: counts, per-stage seconds (the paper's timing table), FPS and the config."""
    import dataclasses

    stats = slam.stats()
    return {
        "frames": stats.frames,
        "keyframes": stats.keyframes,
        "loops_accepted": stats.loops_accepted,
        "loops_rejected": stats.loops_rejected,
        "passes_rejected": stats.passes_rejected,
        "pgo_runs": stats.pgo_runs,
        "stage_seconds": dict(stats.stage_seconds),
        "wall_seconds": wall,
        "fps": stats.frames / wall if wall > 0 else 0.0,
        "interrupted": interrupted,
        "restarted_in_stride": restarted,
        "model": args.model or str(DEFAULT_MODEL),
        "config": dataclasses.asdict(slam.config),
    }
