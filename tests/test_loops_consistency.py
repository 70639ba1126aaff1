"""Pairwise consistency before a pass enters the graph: neighbour cycles and the loop gate (PCM)."""

from __future__ import annotations

import numpy as np

from vista_edge.geometry import sim3
from vista_edge.loops.consistency import (
    MIN_SAMPLES,
    LoopGate,
    Thresholds,
    check_neighbours,
    disagreement,
    largest_consistent_set,
)


def _pose(rho=(0.0, 0.0, 0.0), phi=(0.0, 0.0, 0.0), sigma=0.0) -> np.ndarray:
    return sim3.exp(np.array([*rho, *phi, sigma], dtype=float))


def _learnt(rotation: float = 0.01, translation: float = 0.01) -> Thresholds:
    thresholds = Thresholds()
    for _ in range(MIN_SAMPLES):
        thresholds.add(rotation, translation)
    return thresholds


def test_disagreement_is_unit_free_angle_and_distance_over_depth() -> None:
    a = _pose(rho=(1.0, 2.0, 0.5), phi=(0.1, 0.0, 0.0), sigma=0.3)
    b = a.copy()
    b[:3, 3] += [0.0, 0.3, 0.4]
    b[:3, :3] = b[:3, :3] @ sim3.exp(np.array([0, 0, 0, 0, 0, 0.2, 0.0]))[:3, :3]
    rotation, translation = disagreement(a, b, depth=2.0)
    assert np.isclose(rotation, 0.2) and np.isclose(translation, 0.25)
    assert disagreement(a, a, depth=2.0) == (0.0, 0.0)


def test_largest_consistent_set_is_unique_or_none() -> None:
    consistent = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1]], dtype=bool)
    assert largest_consistent_set(consistent) == (0, 1)
    assert largest_consistent_set(np.eye(3, dtype=bool)) is None  # three singletons: a tie
    assert largest_consistent_set(np.ones((4, 4), dtype=bool)) == (0, 1, 2, 3)


def test_the_pass_that_disagrees_with_the_others_is_left_out_once_thresholds_are_learnt() -> None:
    right = [_pose(rho=(0.001 * k, 0.0, 0.0)) for k in range(3)]
    wrong = _pose(rho=(0.5, 0.0, 0.0), phi=(0.0, 0.4, 0.0))
    placements = [right[0], wrong, right[1], right[2]]
    depths = [2.0] * 4
    assert check_neighbours(placements, depths, Thresholds()) == [True] * 4  # nothing learnt yet: keep all
    thresholds = _learnt()
    assert check_neighbours(placements, depths, thresholds) == [True, False, True, True]
    assert len(thresholds.samples) == MIN_SAMPLES + 6  # every pair measured feeds the thresholds
    # two passes that disagree: no majority, both stay (the PGO's outlier weights decide)
    assert check_neighbours([right[0], wrong], depths[:2], _learnt()) == [True, True]


def test_thresholds_follow_the_median_of_what_was_seen_with_a_floor() -> None:
    thresholds = _learnt(rotation=0.02, translation=0.03)
    np.testing.assert_allclose(thresholds.limits(), [8 * 0.02, 8 * 0.03])
    np.testing.assert_allclose(thresholds.limits(loop=True), [24 * 0.02, 24 * 0.03])
    assert np.all(_learnt(0.0, 0.0).limits() == np.array(Thresholds().floor))


def test_a_loop_waits_for_a_consistent_loop_and_an_unconfirmed_one_expires() -> None:
    gate = LoopGate(_learnt(), window=5)
    drifted = _pose(rho=(1.0, 0.0, 0.0), phi=(0.0, 0.0, 0.3))  # where view i is now
    corrected = _pose(rho=(1.5, 0.2, 0.0), phi=(0.0, 0.0, 0.1))  # where the loop puts it
    assert gate.offer(50, 3, corrected, drifted, 2.0, "first") == []  # a large correction: wait
    # the next view's loop sees the same drift (its own pose moved by the same correction)
    step = _pose(rho=(0.05, 0.0, 0.0))
    correction = corrected @ np.linalg.inv(drifted)
    assert gate.offer(51, 4, correction @ drifted @ step, drifted @ step, 2.0, "second") == ["second", "first"]
    # a wrong loop nearby with another correction is never confirmed, then expires
    wrong = _pose(rho=(-1.0, 1.0, 0.0), phi=(0.5, 0.0, 0.0))
    assert gate.offer(52, 30, wrong, drifted, 2.0, "wrong") == []
    assert gate.expire(55) == []  # still in its window
    expired = gate.expire(None)
    assert [(loop.i, loop.j) for loop in expired] == [(52, 30)] and gate.rejected == 1


def test_a_loop_that_needs_no_correction_enters_at_once() -> None:
    gate = LoopGate(_learnt(), window=5)
    here = _pose(rho=(1.0, 2.0, 0.0))
    assert gate.offer(60, 2, here @ _pose(rho=(0.01, 0.0, 0.0)), here, 2.0, "agrees") == ["agrees"]
