"""The program's name and its one channel to the user: every line on stderr is a logging record.

`PROGRAM` starts every line; a sub-command's lines start with `command(name)` (`vista-edge eval`).
An entry point (`vista_edge.entry`) calls `configure` once: one handler on the root logger writes
each record as one line, `vista-edge: message`, `vista-edge: warning: message` or
`vista-edge: error: message` by its level, so a line reads the same whichever module, thread or
process it comes from. A process the run spawns (the keyframe process, the view) starts with
logging unset and calls `configure` itself; the keyframe process takes the parent's `levels()`
(-q, --verbose). The handler writes to whatever `sys.stderr` is when the line goes out, so a
`--log-file` tee and a test's capture both see it. Results (doctor's table, eval's numbers,
export's stage lines) go to stdout with `print`, not here.
"""

from __future__ import annotations

import logging
import sys
from typing import TextIO

PROGRAM = "vista-edge"
PACKAGES = ("vista_edge", "runtime", "export")  # their loggers print from INFO up; other libraries from WARNING
TAGS = {logging.WARNING: "warning: ", logging.ERROR: "error: ", logging.CRITICAL: "error: "}


def command(name: str) -> str:
    """A sub-command's name in its usage and its lines: `vista-edge doctor`."""
    return f"{PROGRAM} {name}"


def command_logger(name: str, program: str) -> logging.LoggerAdapter:
    """The logger `name`, whose lines start with `program` (a sub-command's) instead of the entry point's."""
    return logging.LoggerAdapter(logging.getLogger(name), {"program": program})


class LineFormatter(logging.Formatter):
    """`program: [warning: |error: ]message`; a record's own `program` (a sub-command's) wins."""

    def __init__(self, program: str) -> None:
        super().__init__()
        self.program = program

    def format(self, record: logging.LogRecord) -> str:
        program = getattr(record, "program", self.program)
        line = f"{program}: {TAGS.get(record.levelno, '')}{record.getMessage()}"
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        return line


class StderrHandler(logging.StreamHandler):
    """A stream handler on the current `sys.stderr` (looked up per line, never kept)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self) -> TextIO:  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, _value: TextIO) -> None:
        pass


def levels() -> dict[str, int]:
    """The levels set on our loggers in this process (-q, --verbose), for a spawned process's `configure`."""
    loggers = logging.Logger.manager.loggerDict.items()
    return {
        name: logger.level
        for name, logger in loggers
        if isinstance(logger, logging.Logger) and name.split(".")[0] in PACKAGES and logger.level
    }


def configure(program: str = PROGRAM, levels: dict[str, int] | None = None) -> None:
    """Install the one stderr handler for `program` (replacing one installed before, as a second
    in-process run does) and let our packages print from INFO up, or from the given `levels`."""
    root = logging.getLogger()
    for handler in [handler for handler in root.handlers if isinstance(handler, StderrHandler)]:
        root.removeHandler(handler)
    handler = StderrHandler()
    handler.setFormatter(LineFormatter(program))
    root.addHandler(handler)
    for name in PACKAGES:
        logging.getLogger(name).setLevel(logging.INFO)
    for name, level in (levels or {}).items():
        logging.getLogger(name).setLevel(level)
