"""Frontend factories for `--frontend-factory live_factories:NAME` in the tests (called in the keyframe process)."""

from __future__ import annotations

from oracle_frontend import OracleAdapter, render_sequence
from scene_flights import still_sequence


def loop2_oracle() -> OracleAdapter:
    """The scenes oracle on the rendered `loop2` flight."""
    return OracleAdapter(render_sequence("loop2"))


def still_oracle() -> OracleAdapter:
    """The scenes oracle on the rendered still camera (`scene_flights.still_sequence`)."""
    return OracleAdapter(still_sequence())


not_callable = 42
