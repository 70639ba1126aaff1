"""`--version` of every command: our version and the libraries that decide what a run can do.

A bug report or a robot's log needs more than "0.1.0": which onnxruntime build (CPU, GPU,
OpenVINO wheels all install the same module) and which execution providers it offers, and for
`vista-export` torch's version. Nothing here needs a model; onnxruntime and torch are imported
only when `--version` is given, never at parse time.
"""

from __future__ import annotations

import argparse
import importlib.metadata
from collections.abc import Callable, Sequence
from typing import Any

from vista_edge import __version__

Describe = Callable[[], list[str]]


def onnxruntime_lines() -> list[str]:
    """onnxruntime's version, the distribution(s) that installed it, its device and providers."""
    try:
        import onnxruntime
    except ImportError:
        return ["onnxruntime: not installed (pip install -e '.[cpu]', '.[gpu]' or '.[openvino]')"]
    builds = importlib.metadata.packages_distributions().get("onnxruntime") or ["unknown (built from source?)"]
    return [
        f"onnxruntime {onnxruntime.__version__} (build: {', '.join(sorted(set(builds)))}; "
        f"device {onnxruntime.get_device()})",
        f"execution providers: {', '.join(onnxruntime.get_available_providers())}",
    ]


def runtime_lines(program: str) -> list[str]:
    """What `vista-edge --version` prints."""
    return [f"{program} {__version__}", *onnxruntime_lines()]


class VersionAction(argparse.Action):
    """Like argparse's "version" action, but the text is computed only when asked for."""

    def __init__(self, option_strings: Sequence[str], dest: str, describe: Describe, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)
        self.describe = describe

    def __call__(self, parser: argparse.ArgumentParser, namespace: Any, values: Any, option: str | None = None) -> None:
        print("\n".join(self.describe()), flush=True)  # stdout, as argparse's own version action
        parser.exit(0)


def add_version_argument(parser: argparse.ArgumentParser, describe: Describe) -> None:
    """`--version`: print `describe()` and exit 0, before any other argument is checked."""
    parser.add_argument(
        "--version",
        action=VersionAction,
        describe=describe,
        help="print the version, the onnxruntime build and its execution providers, and exit",
    )
