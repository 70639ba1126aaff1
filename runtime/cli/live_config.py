"""The command line of a live run as a frozen `LiveRunConfig`: built once, here, and nowhere else."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from runtime.cli.inputs import provider_choice, recording_of
from runtime.cli.live_options import live_options
from runtime.live.config import LiveRunConfig
from runtime.stream.frames import parse_mounting
from vista_edge.errors import ConfigError


def live_run_config(args: argparse.Namespace, frontend_factory: str | Callable[[], Any] | None = None) -> LiveRunConfig:
    """Check the live arguments together and freeze them; `frontend_factory` (Python callers) wins
    over `--frontend-factory`. ConfigError naming the fix when they do not fit."""
    options = live_options(args)
    factory = frontend_factory if frontend_factory is not None else getattr(args, "frontend_factory", None)
    remote = getattr(args, "frontend", None)
    if remote is not None and factory is not None:
        raise ConfigError("--frontend and --frontend-factory both name the network: keep one")
    ros2_bag = getattr(args, "ros2_bag", None)
    point_conf_thres = 0.0
    if ros2_bag:
        from runtime.cli.run_config import run_config

        point_conf_thres = run_config(args).point_conf_thres
    return LiveRunConfig(
        options=options,
        output=Path(args.output),
        mounting=parse_mounting(options.mount, options.lever_arm),
        recording=recording_of(args),
        model=args.model,
        pipeline_config=args.config,
        providers=provider_choice(args),
        remote=remote,
        frontend_factory=factory,
        ros2_bag=Path(ros2_bag) if ros2_bag else None,
        point_conf_thres=point_conf_thres,
    )
