"""SlamBackend: a pose-graph update says whether a loop closure is behind it (a reset may follow)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from runtime.live.keyframes import SlamBackend
from runtime.sources.base import Frame


class ScriptedSlam:
    """Steps that report (optimized, loops accepted so far), with no keyframes to hand over."""

    keyframe_count = 0

    def __init__(self, script: list[tuple[bool, int]]) -> None:
        self.script = iter(script)
        self.loops = 0

    def step(self, rgb, timestamp):
        optimized, self.loops = next(self.script)
        return SimpleNamespace(is_keyframe=False, optimized=optimized, view_id=None)

    def stats(self):
        return SimpleNamespace(loops_accepted=self.loops)


def test_only_the_first_pose_graph_update_after_an_accepted_loop_is_a_loop_closure():
    # a loop is accepted at step 1; background PGO applies its result two steps later
    script = [(True, 0), (False, 1), (False, 1), (True, 1), (True, 1), (True, 2)]
    backend = SlamBackend(ScriptedSlam(script))
    frame = Frame(rgb=np.zeros((8, 8, 3), np.uint8), timestamp_ns=0, seq=0)
    updates = [backend.process(frame) for _ in script]
    assert [None if u is None else u.loop_closure for u in updates] == [False, None, None, True, False, True]
