"""Shared entry-point wrapper: known errors become one stderr line and exit code 2; stops end cleanly.

It sets up the one stderr channel first (`vista_edge.program.configure`): the error line, the stop
line and every warning of the run are logging records in the same one-line format.

The stop signals are taken over first (`vista_edge.stop`), before any heavy import, so a
signal during start-up is recorded instead of killing the process or vanishing in an import.
SIGXFSZ is ignored so that a file-size limit (`ulimit -f`) makes a write fail with EFBIG, which
the writers report as one line, instead of killing the process mid-write. A console script keeps
its handlers to the end and ignores the stop signals at exit, so a signal just after the last
line still ends in the run's own exit code (0 or 130), never the signal's default action.
"""

from __future__ import annotations

import atexit
import logging
import signal
from collections.abc import Callable, Sequence

from vista_edge.errors import VistaEdgeError
from vista_edge.program import configure
from vista_edge.stop import STOP_SIGNALS, Stopped, reset_stop_signals

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
_CLOSE_AT_EXIT: list[Callable[[], None]] = []
log = logging.getLogger(__name__)


def close_at_exit(callback: Callable[[], None]) -> None:
    """Call `callback` once the entry point has printed its last line (so a --log-file copy keeps it)."""
    _CLOSE_AT_EXIT.append(callback)


def run_entry_point(program: str, main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None) -> int:
    """Run `main(argv)`; print a `VistaEdgeError` as `program: error: message` and return 2."""
    signals = reset_stop_signals().install()
    configure(program)
    previous_xfsz = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        return main(argv)
    except VistaEdgeError as err:
        log.error("%s", err)
        return EXIT_USER_ERROR
    except Stopped as stop:
        log.info("stopped by %s", stop.name)
        return stop.exit_code
    except KeyboardInterrupt:
        log.info("interrupted")
        return EXIT_INTERRUPTED
    finally:
        while _CLOSE_AT_EXIT:
            _CLOSE_AT_EXIT.pop()()
        if argv is None:
            atexit.register(ignore_late_stops)  # a console script: no default action until the process is gone
        else:
            signals.uninstall()  # a caller (a test) gets its handlers back
            signal.signal(signal.SIGXFSZ, previous_xfsz)


def ignore_late_stops() -> None:
    """After the last line, a stop signal has nothing left to stop: ignore it rather than die by it.

    Run at exit, after the threads are joined: until then the run's handler records a late
    signal; the interpreter then restores the default action only for handlers it set itself.
    """
    for number in STOP_SIGNALS:
        signal.signal(number, signal.SIG_IGN)
