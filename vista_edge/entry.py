"""Shared entry-point wrapper: known errors become one stderr line and exit code 2."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from vista_edge.errors import VistaEdgeError

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


def run_entry_point(program: str, main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None) -> int:
    """Run `main(argv)`; print a `VistaEdgeError` as `program: error: message` and return 2."""
    try:
        return main(argv)
    except VistaEdgeError as err:
        print(f"{program}: error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"{program}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
