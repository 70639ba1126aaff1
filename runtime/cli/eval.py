"""`vista-edge eval GROUNDTRUTH ESTIMATE`: absolute trajectory error of an estimate against ground truth.

The arguments and the numbers are evo's `evo_ape tum GT EST --align --correct_scale`; arguments
that look swapped (a vista-edge output given as the ground truth) get a one-line warning.
Parsing imports nothing heavy; matplotlib is imported only to draw the plot.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from vista_edge import json_safe
from vista_edge.errors import InputError, OutputError
from vista_edge.program import PROGRAM, command, command_logger
from vista_edge.versions import add_version_argument, runtime_lines

if TYPE_CHECKING:
    from vista_edge.evaluation import AteResult
    from vista_edge.trajectory import Trajectory

COMMAND = command("eval")
log = command_logger(__name__, COMMAND)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=COMMAND,
        description="ATE RMSE of a TUM trajectory against ground truth, after timestamp association and alignment.",
    )
    parser.add_argument(
        "gt",
        type=Path,
        metavar="GROUNDTRUTH",
        help="reference trajectory, TUM format 'timestamp tx ty tz qx qy qz qw', or a ROS bag with --groundtruth-topic",
    )
    parser.add_argument("est", type=Path, metavar="ESTIMATE", help="estimated trajectory, TUM format (evo's order)")
    parser.add_argument(
        "--align",
        choices=("sim3", "se3", "none"),
        default="sim3",
        help="sim3 (default, monocular: also fits scale), se3 (metric estimates) or none",
    )
    parser.add_argument(
        "--groundtruth-topic",
        metavar="TOPIC",
        help="GROUNDTRUTH is a ROS 1 .bag or ROS 2 bag folder: its PoseStamped, Odometry or tf (/tf:CHILD) topic",
    )
    parser.add_argument(
        "--max-dt", type=float, default=0.01, help="max timestamp difference of a pair, seconds (default 0.01)"
    )
    output = parser.add_mutually_exclusive_group()
    output.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    output.add_argument("--no-plot", action="store_true", help="print the table but draw no PNG")
    add_version_argument(parser, lambda: runtime_lines(PROGRAM))
    parser.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="PNG of the aligned trajectories (default: ESTIMATE with .ate.png; with --json only when given)",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    from runtime.cli.eval_order import swapped_warning
    from vista_edge.evaluation import evaluate_ate
    from vista_edge.formats import read_tum

    warning = swapped_warning(args.gt, args.est)
    if warning is not None:
        log.warning("%s", warning)
    result = evaluate_ate(read_tum(args.est), reference(args), align=args.align, max_dt=args.max_dt)
    # the numbers first: a plot that cannot be written must not cost them
    if args.json:
        print(json_safe.dumps(result.summary(), indent=None), end="", flush=True)
    else:
        print(format_table(result.summary(), args.align), flush=True)
    default_plot = args.est.with_suffix(".ate.png")
    if args.plot is None and (args.json or args.no_plot):
        return 0
    plot_path = plot_target(args.plot, default_plot)
    try:
        draw_plot(result, plot_path, title=f"{args.est.name} against {args.gt.name} ({args.align})")
    except OutputError as err:
        if args.plot is not None:
            raise
        log.warning("no plot: %s", err)
        return 0
    if not args.json:
        print(f"plot: {plot_path}")
    return 0


def reference(args: argparse.Namespace) -> Trajectory:
    """The ground truth: a TUM file, or a bag's `--groundtruth-topic`."""
    if args.groundtruth_topic:
        from runtime.sources.ros_groundtruth import read_groundtruth

        return read_groundtruth(args.gt, args.groundtruth_topic)
    if args.gt.is_dir() or args.gt.suffix == ".bag":
        raise InputError(f"{args.gt} is a ROS bag: name its ground-truth topic with --groundtruth-topic TOPIC")
    from vista_edge.formats import read_tum

    return read_tum(args.gt)


def plot_target(requested: Path | None, default: Path) -> Path:
    """Where the plot goes: the default, a folder's `<estimate>.ate.png`, or the path with `.png` added."""
    if requested is None:
        return default
    if requested.is_dir():
        return requested / default.name
    return requested if requested.suffix else requested.with_name(requested.name + ".png")


def format_table(summary: dict[str, float | int], align: str) -> str:
    """A two-column table of the statistics, metres when the ground truth is metric."""
    lines = [f"ATE ({align} alignment)"]
    for key, value in summary.items():
        shown = str(value) if isinstance(value, int) else f"{value:.6f}"
        lines.append(f"  {key:<11}{shown:>14}")
    return "\n".join(lines)


def draw_plot(result: AteResult, path: Path, *, title: str) -> None:
    """Top view (x-y) of reference and aligned estimate, and the error over time."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise OutputError(
            "drawing the plot needs matplotlib: pip install 'vista-edge[plot]', or pass --no-plot"
        ) from None
    figure, (top, over_time) = plt.subplots(1, 2, figsize=(11, 4.5))
    top.plot(result.ref_xyz[:, 0], result.ref_xyz[:, 1], "k--", label="ground truth")
    top.plot(result.est_aligned_xyz[:, 0], result.est_aligned_xyz[:, 1], "C0-", label="estimate (aligned)")
    top.set_xlabel("x")
    top.set_ylabel("y")
    top.set_aspect("equal", adjustable="datalim")
    top.legend()
    top.set_title("top view")
    figure.suptitle(title, fontsize=10)
    over_time.plot(result.timestamps - result.timestamps[0], result.errors, "C3-")
    over_time.set_xlabel("time since first pair [s]")
    over_time.set_ylabel("translation error")
    over_time.set_title(f"ATE RMSE {result.rmse:.4f} over {result.pairs} pairs")
    figure.tight_layout()
    try:
        figure.savefig(path, dpi=100)
    except OSError as err:
        raise OutputError(f"cannot write plot {path} ({err.strerror}): choose a writable --plot path") from None
    finally:
        plt.close(figure)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    return run(args)
