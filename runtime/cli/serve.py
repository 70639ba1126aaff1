"""`vista-edge serve MODEL_DIR [--port GRPC_PORT]`: the network for robots, on PyTriton's Triton server.

Parsing imports nothing heavy; a bad model folder or provider list is one line before the server
starts. The server runs until SIGINT / SIGTERM / SIGHUP (exit 0, or 130 after Ctrl-C).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from runtime.cli.triton_repo import add_batching_arguments, repository_options
from vista_edge.program import command, command_logger

COMMAND = command("serve")
log = command_logger(__name__, COMMAND)


def port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 0 < value < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port (1-65535)")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=COMMAND,
        description="Serve an export folder to robots (--frontend triton://HOST:PORT) on a real Triton server.",
    )
    parser.add_argument("model", metavar="MODEL_DIR", help="export folder from vista-export")
    parser.add_argument("--port", type=port, default=8001, help="gRPC port (default 8001)")
    parser.add_argument("--address", default="0.0.0.0", help="address to listen on (default 0.0.0.0: every interface)")
    parser.add_argument(
        "--providers",
        metavar="LIST",
        default=None,
        help="execution providers in order of preference, e.g. tensorrt,cuda,cpu (default: whatever this build has)",
    )
    add_batching_arguments(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    from runtime.onnx.providers import parse_choice
    from runtime.triton.serve import serve
    from vista_edge.contract import read_manifest
    from vista_edge.stop import stop_signals

    parse_choice(args.providers, ())  # a typo is one line before the server starts
    read_manifest(args.model)
    signals = stop_signals()
    serve(
        args.model,
        repository_options(args, providers=args.providers or ""),
        port=args.port,
        address=args.address,
        until=lambda: signals.requested,
    )
    if signals.requested:
        log.info("%s: server stopped", signals.first)
    return signals.exit_code


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(sys.argv[1:] if argv is None else argv))
