"""`WorkQueue`: units run in order, shedding drops only the oldest neighbour passes, a raised unit is remembered."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.slam import WorkKind, WorkQueue


def queue_of(kinds: list[WorkKind], ran: list[int] | None = None) -> WorkQueue:
    queue = WorkQueue()
    for k, kind in enumerate(kinds):
        queue.add(k // 3, kind, (lambda k=k: ran.append(k)) if ran is not None else (lambda: None))
    return queue


def test_units_run_oldest_first_and_the_waiting_view_follows() -> None:
    ran: list[int] = []
    queue = queue_of([WorkKind.PASS, WorkKind.LOOPS, WorkKind.PGO, WorkKind.PASS], ran)
    assert queue.first_view(default=99) == 0
    for _ in range(3):
        queue.run_next()
    assert ran == [0, 1, 2] and len(queue) == 1 and queue.first_view(default=99) == 1
    queue.run_next()
    assert len(queue) == 0 and queue.first_view(default=99) == 99 and not queue.interrupted


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(list(WorkKind)), max_size=25), st.integers(0, 30))
def test_shedding_drops_the_oldest_passes_only_until_few_enough_wait(kinds: list[WorkKind], max_units: int) -> None:
    queue = queue_of(kinds)
    units = list(queue)
    shed = queue.shed(WorkKind.PASS, max_units)
    passes = [unit for unit in units if unit.kind is WorkKind.PASS]
    assert shed == min(len(passes), max(0, len(units) - max_units))
    dropped = passes[:shed]
    assert list(queue) == [unit for unit in units if unit not in dropped]  # order kept, oldest passes gone


def test_a_unit_that_raises_leaves_the_queue_interrupted() -> None:
    def stop() -> None:
        raise KeyboardInterrupt

    queue = WorkQueue()
    queue.add(0, WorkKind.PASS, stop)
    queue.add(0, WorkKind.PGO, lambda: None)
    with pytest.raises(KeyboardInterrupt):
        queue.run_next()
    assert queue.interrupted and len(queue) == 1
    queue.clear()
    assert len(queue) == 0
