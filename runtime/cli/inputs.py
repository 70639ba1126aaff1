"""What the command line names as input: the recording (a typed `Recording`) and the provider choice.

Shared by the recorded run (`runtime.cli.run`) and the live run's configuration
(`runtime.cli.live_config`): both read the input options the same way.
"""

from __future__ import annotations

import argparse
from typing import Any

from runtime.sources.recording import KINDS, Recording, check_recording, open_recording
from vista_edge.errors import InputError

NO_INPUT = (
    "no input given: use --images GLOB, --video FILE, --tum DIR, --euroc DIR or --rosbag PATH (or a camera option)"
)


def recording_of(args: argparse.Namespace) -> Recording | None:
    """The recording the arguments name, or None (a live camera, or no input at all)."""
    for kind in KINDS:
        path = getattr(args, kind, None)
        if path:
            if kind == "rosbag":
                topics = getattr(args, "image_topic", None), getattr(args, "groundtruth_topic", None)
                return Recording(kind, str(path), *topics)
            return Recording(kind, str(path))
    return None


def check_inputs(args: argparse.Namespace) -> None:
    """The cheap checks of the input arguments, before the output folder is checked or anything opens.

    No input, a recording path that does not exist and bad live options (a `--gps-origin` off the
    globe, a bad `--camera-mount`) are one line each, so a typo is reported as what it is. Nothing is
    opened or decoded here: the source itself is still opened only once the output folder is known good.
    """
    from runtime.cli.live_options import live_options, wants_live
    from runtime.stream.frames import parse_mounting

    if wants_live(args):
        options = live_options(args)
        parse_mounting(options.mount, options.lever_arm)
    recording = recording_of(args)
    if recording is not None:
        check_recording(recording)
    elif not wants_live(args):
        raise InputError(NO_INPUT)


def open_source(args: argparse.Namespace) -> Any:
    """The recorded FrameSource the arguments name."""
    recording = recording_of(args)
    if recording is None:
        raise InputError(NO_INPUT)
    return open_recording(recording)


def provider_choice(args: argparse.Namespace) -> Any:
    """`--providers` / `--provider-option` as a validated `ProviderChoice` (one-line ConfigError otherwise)."""
    from runtime.onnx.providers import parse_choice

    return parse_choice(getattr(args, "providers", None), getattr(args, "provider_option", None) or ())
