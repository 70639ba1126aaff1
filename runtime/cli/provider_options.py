"""`--providers` and `--provider-option`: declared the same way for a run and for `vista-edge doctor`."""

from __future__ import annotations

import argparse


def add_provider_arguments(parser: argparse.ArgumentParser) -> None:
    """--providers and --provider-option (also used by `vista-edge doctor`)."""
    parser.add_argument(
        "--providers",
        metavar="LIST",
        default=None,
        help="execution providers in order of preference, CPU always last: e.g. tensorrt,cuda,cpu or "
        "openvino:GPU,cpu or cuda:1 (default: tensorrt,cuda,cpu, whichever this onnxruntime build has)",
    )
    parser.add_argument(
        "--provider-option",
        action="append",
        default=[],
        metavar="PROVIDER.OPTION=VALUE",
        help="repeatable, e.g. tensorrt.fp16=false, tensorrt.workspace_gb=4, cuda.conv_algo=heuristic, "
        "openvino.precision=FP16, cpu.threads=2, cpu.spinning=false (all of them: docs/providers.md)",
    )
