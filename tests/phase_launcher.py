"""Test-only launcher: a console script's real `main`, with the fault harness's phase hook installed.

`python tests/phase_launcher.py [--hold=NAME[,NAME…]] SCRIPT [ARG…]` runs SCRIPT (`vista-edge`,
`vista-export`) exactly as its console script does, after `vista_edge.phases.watch` has installed a
hook that prints `SCRIPT: phase: NAME` on stderr at every phase boundary (start, model, frames,
final-pgo, write, done; the export's stages). A harness waits for that line and then sends its
signal, so a fault test never depends on sleeps. With `--hold`, the run also waits at those
boundaries until a stop signal arrives (at most `HOLD_MAX_S`): a stop "mid-phase" then lands
inside the phase every time, however fast the machine is.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points

from vista_edge.phases import watch
from vista_edge.stop import stop_signals

HOLD_MAX_S = 60.0
HOLD_POLL_S = 0.01


def phase_hook(script: str, hold: Sequence[str]) -> Callable[[str], None]:
    """Print each phase; at a held one, wait for the next stop signal."""

    def hook(name: str) -> None:
        signals = stop_signals()
        seen = len(signals.received)  # counted before the line goes out: the harness may answer at once
        print(f"{script}: phase: {name}", file=sys.stderr, flush=True)
        if name in hold:
            deadline = time.monotonic() + HOLD_MAX_S
            while len(signals.received) == seen and time.monotonic() < deadline:
                time.sleep(HOLD_POLL_S)

    return hook


def launch(argv: list[str]) -> int:
    hold: list[str] = []
    if argv and argv[0].startswith("--hold="):
        hold = argv.pop(0).removeprefix("--hold=").split(",")
    script, *args = argv
    (entry,) = entry_points(group="console_scripts", name=script)
    watch(phase_hook(script, hold))
    sys.argv = [script, *args]
    return entry.load()()  # argv None: the console script's own start and exit


if __name__ == "__main__":
    sys.exit(launch(sys.argv[1:]))
