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


NO_INPUT = (
    "no input given: use --images GLOB, --video FILE, --tum DIR, --euroc DIR or --rosbag PATH (or a camera option)"
)


def check_inputs(args: argparse.Namespace) -> None:
    """The cheap checks of the input arguments, before the output folder is checked or anything opens.

    No input, a recording path that does not exist and bad live options (a `--gps-origin` off the
    globe, a bad `--camera-mount`) are one line each, so a typo is reported as what it is. Nothing is
    opened or decoded here: the source itself is still opened only once the output folder is known good.
    """
    from runtime.live.frames import parse_mounting
    from runtime.live.options import live_options, wants_live
    from runtime.sources import recorded

    if wants_live(args):
        options = live_options(args)
        parse_mounting(options.mount, options.lever_arm)
    if args.images:
        recorded.image_paths(args.images)
    elif args.video:
        recorded.video_path(args.video)
    elif args.tum:
        recorded.tum_listing(args.tum)
    elif args.euroc:
        recorded.euroc_listing(args.euroc)
    elif getattr(args, "rosbag", None):
        from runtime.sources.rosbag import bag_path

        bag_path(args.rosbag)
    elif not wants_live(args):
        raise InputError(NO_INPUT)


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
    if getattr(args, "rosbag", None):
        from runtime.sources.rosbag import open_rosbag

        return open_rosbag(args.rosbag, args.image_topic, args.groundtruth_topic)
    raise InputError(NO_INPUT)


def provider_choice(args: argparse.Namespace) -> Any:
    """`--providers` / `--provider-option` as a validated `ProviderChoice` (one-line ConfigError otherwise)."""
    from runtime.providers import parse_choice

    return parse_choice(getattr(args, "providers", None), getattr(args, "provider_option", None) or ())


_CHOSEN: list[Any] = []


def choose_providers(choice: Any) -> None:
    """Record this command line's provider choice for the jobs it builds (`chosen_providers`)."""
    _CHOSEN[:] = [choice]


def chosen_providers() -> Any:
    """The choice `choose_providers` recorded in this process, or None (the default order)."""
    return _CHOSEN[0] if _CHOSEN else None


def open_frontend(
    model: str | None, threads: int | None = None, providers: Any = None, remote: str | None = None
) -> Any:
    """The ONNX frontend of `model`, or the bundled tiny model with a warning.

    `providers`: a `runtime.providers.ProviderChoice`, `"tensorrt,cuda,cpu"`-style text or None
    (the default order); `threads` is `cpu.threads` unless the choice sets it. `remote`
    (`triton://HOST:PORT`): the network on a Triton server, `model` (if given) its fallback.
    """
    if remote is not None:
        from runtime.triton.resilient import open_remote

        return open_remote(remote, model, threads=threads, providers=providers)
    from runtime.frontend import OnnxFrontend

    if model is None:
        print(
            f"{PROGRAM}: warning: no --model given, using the bundled tiny random model: its poses mean nothing; "
            "export a real checkpoint with vista-export and pass --model DIR",
            file=sys.stderr,
        )
        model = str(DEFAULT_MODEL)
    return OnnxFrontend(model, providers=providers, threads=threads)
