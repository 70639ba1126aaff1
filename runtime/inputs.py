"""Opening what a run reads: the recorded source the arguments name, and the ONNX frontend.

Shared by the recorded run (`runtime.cli_run`) and the live loop (`runtime.live`), so neither
imports the other.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from vista_edge.errors import InputError

PROGRAM = "vista-edge"
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "tiny"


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
