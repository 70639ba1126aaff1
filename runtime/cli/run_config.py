"""The config a run uses, the official run-level keys, and `--print-config`.

Recorded runs start from the named preset or YAML (`default` when none); live runs from the
`live` preset with a YAML on top (`runtime.keyframes.job.live_config`). Of the official keys that
configure the desktop run, `output_dir` is honoured (the output folder when `-o` is not given;
`-o` wins, and says so when they differ: `runtime.cli.output_choice`); `device`, `STA_pretrain_path`
and `random_seed` cannot mean anything here, so each one given is refused in one line naming
what to use instead.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from vista_edge.program import PROGRAM

REFUSED = {
    "device": "choose the execution providers with --providers (default: tensorrt,cuda,cpu, whichever this "
    "onnxruntime build has)",
    "STA_pretrain_path": "the runtime runs ONNX exports: export the checkpoint with vista-export and pass --model DIR",
    "random_seed": "a recorded run draws no random numbers; a live run's RANSAC uses OpenCV's own fixed "
    "generator, and its keyframes depend on timing, which no seed controls",
}


def run_config(args: argparse.Namespace) -> Any:
    """The `SlamConfig` of this command line (live preset for live runs), `--verbose` applied."""
    from runtime.cli.live_options import wants_live
    from runtime.keyframes.job import live_config
    from vista_edge.config import load_config

    config = live_config(args.config) if wants_live(args) else load_config(args.config)
    return config.replace(verbose=True) if args.verbose else config


def named_vocabulary_warning(args: argparse.Namespace, config: Any) -> str | None:
    """The fallback warning when the user's YAML itself names the official vocabulary and it is missing.

    Every preset names `pretrains/ORBvoc.txt`, as the official configs do; a fresh clone has no such
    file, so a preset's (or the built-in default's) vocabulary falls back to token retrieval quietly,
    and summary.json records it. A path the user wrote down is worth the one line.
    """
    from vista_edge.config import PRESETS, parse_yaml, read_utf8
    from vista_edge.loops.selection import fallback_warning, official_vocabulary_missing

    if args.config is None or args.config in PRESETS or not config.loop_closure:
        return None
    named = parse_yaml(read_utf8(Path(args.config)), args.config).get("vocab_path")
    if named is None or named != config.vocab_path or not official_vocabulary_missing(named):
        return None
    return fallback_warning(named)


def refused_keys(config: Any) -> list[str]:
    """One line per official desktop key the config sets that a robot run cannot honour."""
    return [
        f"config key {key!r} ({getattr(config, key)!r}) is not used: {fix}"
        for key, fix in REFUSED.items()
        if getattr(config, key) is not None
    ]


def config_origin(args: argparse.Namespace) -> str:
    """Where the config came from, in words: `preset live + my.yaml`, `preset default`, `my.yaml`."""
    from runtime.cli.live_options import wants_live
    from vista_edge.config import PRESETS

    name = args.config or ("live" if wants_live(args) else "default")
    if wants_live(args) and name != "live":
        return f"preset live + {name}" if name not in PRESETS else f"preset {name}"
    return f"preset {name}" if name in PRESETS else name


def config_yaml(config: Any, output: str, origin: str) -> str:
    """The effective config as YAML with the official key names, `output_dir` the folder the run writes."""
    import yaml

    values = dataclasses.asdict(config) | {"output_dir": output}
    header = f"# {PROGRAM} effective config ({origin}); run with it: --config FILE\n"
    return header + yaml.safe_dump(values, sort_keys=False, default_flow_style=False)
