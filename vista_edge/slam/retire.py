"""Keyframes beyond the active window move their arrays to a spill, so live memory stays flat.

The window is the newest `active_views` keyframes: what deferred work, the PGO window and the
tracker still read. An older keyframe that a new node touched (a loop pass reads it back)
is spilled again after that use: `Spill.keep` returns a handle unchanged and writes anything new.
"""

from __future__ import annotations

from vista_edge.mapping import ViewGraph
from vista_edge.slam.store import KeyframeStore
from vista_edge.spill import Spill


class Retirement:
    """Retires keyframes of a store and their graph records into `spill` once out of the window."""

    def __init__(self, spill: Spill, active_views: int, keyframes: KeyframeStore, graph: ViewGraph) -> None:
        self.spill, self.active_views, self.keyframes, self.graph = spill, active_views, keyframes, graph
        self._retired = 0  # views below this index live in the spill
        self._nodes_seen = 0

    def retire(self) -> None:
        """Spill the views that left the window, and the old views a node added since the last call touched."""
        limit = self.graph.view_count - self.active_views
        touched = {v for v in self.graph.node_views[self._nodes_seen :] if v < self._retired}
        self._nodes_seen = len(self.graph.node_views)
        for view in [*sorted(touched), *range(self._retired, max(limit, self._retired))]:
            self._spill_view(view)
        self._retired = max(self._retired, limit)

    def _spill_view(self, view: int) -> None:
        keep = self.spill.keep
        self.keyframes.retire(view, keep)
        record = self.graph.views[view]
        best = record.best_maps()
        if best is not None and best.intrinsics is not None:
            best.intrinsics()  # estimated now: the pass's pointmaps it holds are freed
        record.first = keep(record.first) if record.first is not None else None
        record.best = keep(record.best) if record.best is not None else None
