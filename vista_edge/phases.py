"""Phase boundaries of a run, announced on stderr so that a fault harness can act at each one.

`VISTA_EDGE_PHASES=1` prints `vista-edge: phase: NAME` at every boundary (start, model,
frames, final-pgo, write, done). A harness waits for that line and then sends its signal, so a
fault test never depends on sleeps. `VISTA_EDGE_HOLD_PHASE=NAME[,NAME…]` additionally makes the
run wait at those boundaries until a stop signal arrives (at most `HOLD_MAX_S`): a stop "mid-phase"
then lands inside the phase every time, however fast the machine is.
"""

from __future__ import annotations

import os
import sys
import time

from vista_edge.stop import stop_signals

PHASES_ENV = "VISTA_EDGE_PHASES"
HOLD_ENV = "VISTA_EDGE_HOLD_PHASE"
HOLD_MAX_S = 60.0
HOLD_POLL_S = 0.01


def announce(program: str, name: str) -> None:
    """Mark the start of phase `name` (printed only when the harness asked for it)."""
    if not os.environ.get(PHASES_ENV):
        return
    signals = stop_signals()
    seen = len(signals.received)  # counted before the line goes out: the harness may answer at once
    print(f"{program}: phase: {name}", file=sys.stderr, flush=True)
    if name in os.environ.get(HOLD_ENV, "").split(","):
        deadline = time.monotonic() + HOLD_MAX_S
        while len(signals.received) == seen and time.monotonic() < deadline:
            time.sleep(HOLD_POLL_S)
