"""Negative numbers as option values: `--gps-origin -35.36,149.16,584` means what it says.

argparse takes any token that starts with '-' and is not a plain negative number for an
option, so a southern latitude or a camera rolled by -10° was refused ("expected one
argument") unless written `--gps-origin=-35.36,…`. Joining such a value to its option first
keeps every option's own parsing and errors unchanged.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

# One or more comma-separated numbers, the first negative: `-35.36,149.16,584`, `-10,0,0`, `-.5`.
_NEGATIVE_VALUES = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)*$")


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """`[..., "--opt", "-1,2"]` -> `[..., "--opt=-1,2"]` for long options written without '='."""
    joined: list[str] = []
    for token in argv:
        previous = joined[-1] if joined else ""
        if _NEGATIVE_VALUES.match(token) and previous.startswith("--") and "=" not in previous and previous != "--":
            joined[-1] = f"{previous}={token}"
        else:
            joined.append(token)
    return joined
