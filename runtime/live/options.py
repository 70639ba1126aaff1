"""Command-line options of live operation, added to the `vista-edge` parser.

Stub owned by the live work: it adds nothing yet.
"""

from __future__ import annotations

import argparse


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """Add camera, realtime, MAVLink and UDP options to the run parser."""


def wants_live(args: argparse.Namespace) -> bool:
    """True when the parsed arguments ask for the live loop (camera or realtime pacing or a pose link)."""
    return False
