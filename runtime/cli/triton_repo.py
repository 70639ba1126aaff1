"""`vista-edge triton-repo MODEL_DIR -o DIR`: a Triton model repository for a stock Triton server.

Parsing imports nothing heavy; `run` writes the repository (`runtime.triton.repository`) and
prints the command that serves it. The batching options are shared with `vista-edge serve`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from vista_edge.program import command

COMMAND = command("triton-repo")


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive whole number")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return value


def add_batching_arguments(parser: argparse.ArgumentParser) -> None:
    """How the frontend model batches robots and keeps their tokens (both server routes)."""
    group = parser.add_argument_group("robots and batching")
    group.add_argument("--no-batching", action="store_true", help="one request per execution (no dynamic batching)")
    group.add_argument("--max-batch", type=positive_int, default=8, help="requests batched at once (default 8)")
    group.add_argument(
        "--queue-delay-us", type=int, default=2000, help="wait this long for a batch to fill (default 2000)"
    )
    group.add_argument("--max-robots", type=positive_int, default=16, help="robots served at once (default 16)")
    group.add_argument(
        "--views-per-robot", type=positive_int, default=64, help="tokens kept per robot, newest use first (default 64)"
    )
    group.add_argument(
        "--robot-idle", type=positive_float, default=60.0, metavar="S", help="drop a robot silent this long (60)"
    )


def repository_options(args: argparse.Namespace, **fields: object) -> object:
    from runtime.triton.repository import RepositoryOptions

    return RepositoryOptions(
        batching=not args.no_batching,
        max_batch=args.max_batch,
        queue_delay_us=max(0, args.queue_delay_us),
        max_robots=args.max_robots,
        views_per_robot=args.views_per_robot,
        robot_idle_s=args.robot_idle,
        **fields,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=COMMAND,
        description="Write a Triton model repository (onnxruntime graphs + the stateful frontend) from an export.",
        epilog="Serve it: tritonserver --model-repository DIR (or, without a GPU server: vista-edge serve MODEL_DIR)",
    )
    parser.add_argument("model", metavar="MODEL_DIR", help="export folder from vista-export")
    parser.add_argument("-o", "--output", metavar="DIR", required=True, help="repository folder to write")
    parser.add_argument("--overwrite", action="store_true", help="replace a non-empty output folder")
    parser.add_argument("--version", type=positive_int, default=1, help="model version folder (default 1)")
    parser.add_argument("--cpu", action="store_true", help="graphs on CPU instances (default: GPU)")
    parser.add_argument("--instances", type=positive_int, default=1, help="instances per graph (default 1)")
    parser.add_argument("--tensorrt", action="store_true", help="onnxruntime's TensorRT accelerator for the graphs")
    parser.add_argument("--tensorrt-fp32", action="store_true", help="TensorRT in fp32 (default fp16)")
    add_batching_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    from runtime.triton.repository import write_repository

    options = repository_options(
        args,
        version=args.version,
        graph_instances=args.instances,
        gpu=not args.cpu,
        tensorrt=args.tensorrt,
        tensorrt_fp16=not args.tensorrt_fp32,
    )
    out = write_repository(args.model, args.output, options, overwrite=args.overwrite)
    print(
        f"{COMMAND}: wrote {out}/ (encoder, decoder, point_head, vista_frontend; configs checked by Triton's protobuf)"
    )
    print(f"serve it: tritonserver --model-repository {out}  (robots: --frontend triton://HOST:8001)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(sys.argv[1:] if argv is None else argv))
