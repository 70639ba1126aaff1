"""Phase boundaries of a run (start, model, frames, final-pgo, write, done), for a watcher to act at.

A run calls `announce(name)` at each boundary, and by default nothing happens. A watcher installs
its hook with `watch` before the entry point runs: the fault harness's launcher
(`tests/phase_launcher.py`) prints each phase and may hold the run there until its signal
arrives, so a fault test never depends on sleeps. The product reads no environment variable for
it. The keyframe process reports its own phases (final-pgo, write) to the parent and waits for
the go-ahead only while someone watches (`watcher()`), so an unwatched run makes no round trip.
"""

from __future__ import annotations

from collections.abc import Callable

PhaseHook = Callable[[str], None]
_hook: PhaseHook | None = None


def watch(hook: PhaseHook | None) -> None:
    """Call `hook(name)` at every phase boundary of this process from now on (None: no one watches)."""
    global _hook
    _hook = hook


def watcher() -> PhaseHook | None:
    """The installed hook, or None when no one watches."""
    return _hook


def announce(name: str) -> None:
    """Phase `name` starts: the watcher's hook runs (and may hold the run), else nothing."""
    if _hook is not None:
        _hook(name)
