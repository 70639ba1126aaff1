"""Frontend factories for `--frontend-factory live_factories:NAME` in the tests (called in the keyframe process)."""

from __future__ import annotations

from oracle_frontend import OracleAdapter, render_sequence


def loop2_oracle() -> OracleAdapter:
    """The scenes oracle on the rendered `loop2` flight."""
    return OracleAdapter(render_sequence("loop2"))


not_callable = 42
