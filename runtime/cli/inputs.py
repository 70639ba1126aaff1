"""Opening what a run reads: the recorded source the arguments name, and the ONNX frontend.

Shared by the recorded run (`runtime.cli.run`) and the live loop (`runtime.live`), so neither
imports the other.
"""

from __future__ import annotations

import argparse
from typing import Any

from vista_edge.errors import InputError

PROGRAM = "vista-edge"


NO_INPUT = (
    "no input given: use --images GLOB, --video FILE, --tum DIR, --euroc DIR or --rosbag PATH (or a camera option)"
)


def check_inputs(args: argparse.Namespace) -> None:
    """The cheap checks of the input arguments, before the output folder is checked or anything opens.

    No input, a recording path that does not exist and bad live options (a `--gps-origin` off the
    globe, a bad `--camera-mount`) are one line each, so a typo is reported as what it is. Nothing is
    opened or decoded here: the source itself is still opened only once the output folder is known good.
    """
    from runtime.cli.live_options import live_options, wants_live
    from runtime.sources import recorded
    from runtime.stream.frames import parse_mounting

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
    from runtime.onnx.providers import parse_choice

    return parse_choice(getattr(args, "providers", None), getattr(args, "provider_option", None) or ())
