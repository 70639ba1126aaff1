"""The official loop candidate logic, on hand-made similarity tables."""

from __future__ import annotations

import numpy as np
import pytest

from vista_edge.errors import ConfigError
from vista_edge.frontend import EncodedView
from vista_edge.loops import LoopDetector, TokenRetrieval
from vista_edge.loops.retrieval import pooled_token_descriptor

GREY = np.zeros((224, 224), np.uint8)
VIEW = EncodedView(np.zeros((1, 4, 2), np.float32))


class TableRetrieval:
    """Scores from a dict {(i, j): s} (symmetric), default `base`; views in `blind` have no descriptor."""

    def __init__(self, table: dict[tuple[int, int], float], base: float = 0.1, blind: frozenset[int] = frozenset()):
        self.table, self.base, self.blind, self.ids = table, base, blind, []

    def add(self, view_id: int, grey_u8: np.ndarray, encoded_view: EncodedView) -> bool:
        self.ids.append(view_id)
        return view_id not in self.blind

    def similarities(self, view_id: int) -> tuple[np.ndarray, np.ndarray]:
        if view_id in self.blind:
            return np.zeros(0, np.int64), np.zeros(0)
        others = [j for j in self.ids if j != view_id and j not in self.blind]
        scores = [self.table.get((view_id, j), self.table.get((j, view_id), self.base)) for j in others]
        return np.array(others, dtype=np.int64), np.array(scores)


def _detector(table: dict, n_views: int, **kwargs) -> LoopDetector:
    detector = LoopDetector(
        TableRetrieval(table, **{k: kwargs.pop(k) for k in ("base", "blind") if k in kwargs}), **kwargs
    )
    for view in range(n_views):
        detector.add_keyframe(view, GREY, VIEW)
    return detector


def _neighbours(i: int, score: float, count: int = 5) -> dict:
    return {(i, i - d): score for d in range(1, count + 1)}


def test_candidate_needs_a_score_above_the_weakest_recent_neighbour() -> None:
    table = {**_neighbours(100, 0.5), (100, 10): 0.6, (100, 20): 0.5}  # 0.5 is not > tau = 0.5
    assert _detector(table, 101).candidates(100) == [10]


def test_min_distance_and_the_neighbour_window() -> None:
    table = {**_neighbours(100, 0.3), (100, 60): 0.9, (100, 59): 0.8, (100, 98): 0.9}
    # 60 is exactly loop_dist_min away (needs > 40); 98 is a neighbour (j >= i - neighbor_edge_num) -> excluded
    assert _detector(table, 101, loop_nms=0).candidates(100) == [59]
    # with the default nms the scan starts suppressed: last = 97 keeps j < 57 out
    assert _detector({**table, (100, 56): 0.4}, 101).candidates(100) == [56]


def test_suppression_along_the_scan_keeps_the_first_hit_then_skips_nms_views() -> None:
    table = {**_neighbours(200, 0.2), (200, 150): 0.5, (200, 120): 0.9, (200, 100): 0.7, (200, 40): 0.6}
    # scan from 196 down: last = 197; 150 is a hit (197 - 150 > 40), last = 150; 120 is within nms of 150 (30);
    # 100 is a hit (50 > 40), last = 100; 40 is a hit; then sorted by score.
    detector = _detector(table, 201)
    assert [(c.view_id, c.score) for c in detector.ranked_candidates(200)] == [(100, 0.7), (40, 0.6), (150, 0.5)]
    assert detector.candidates(200) == [100, 40, 150]
    assert _detector(table, 201, loop_edge_num=2).candidates(200) == [100, 40]


def test_no_scorable_neighbour_sets_tau_to_one() -> None:
    table = {(100, 10): 0.99}
    blind = frozenset(range(95, 100))
    assert _detector(table, 101, blind=blind).candidates(100) == []
    assert _detector({**table, (100, 1): 1.5}, 101, blind=blind).candidates(100) == [1]


def test_views_without_descriptor_never_become_candidates_nor_move_suppression() -> None:
    table = {**_neighbours(200, 0.2), (200, 150): 0.9, (200, 140): 0.8}
    detector = _detector(table, 201, blind=frozenset({150}))
    # 150 is skipped (no descriptor), so last stays at 197 and 140 is a hit
    assert detector.candidates(200) == [140]
    assert detector.candidates(150) == []


def test_early_views_have_no_candidates() -> None:
    detector = _detector({(30, 0): 0.9}, 31)
    assert all(detector.candidates(i) == [] for i in range(31))


@pytest.mark.parametrize("key", ["neighbor_edge_num", "loop_edge_num", "loop_dist_min", "loop_nms"])
@pytest.mark.parametrize("value", [-1, 2.5, True, "3"])
def test_bad_settings_are_config_errors(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=key):
        LoopDetector(TokenRetrieval(), **{key: value})


def test_keyframe_ids_must_increase() -> None:
    detector = LoopDetector(TokenRetrieval())
    detector.add_keyframe(3, GREY, EncodedView(np.random.default_rng(0).normal(size=(1, 9, 4))))
    with pytest.raises(ValueError, match="increase"):
        detector.add_keyframe(3, GREY, VIEW)


def test_token_descriptor_is_invariant_to_token_offset_and_scale() -> None:
    tokens = np.random.default_rng(1).normal(size=(1, 196, 64)).astype(np.float32)
    base = pooled_token_descriptor(tokens)
    np.testing.assert_allclose(pooled_token_descriptor(3.0 * tokens + 7.0), base, atol=1e-5)
    assert np.linalg.norm(base) == pytest.approx(1.0, abs=1e-6)
    assert pooled_token_descriptor(np.ones((1, 196, 64))) is None


def test_token_retrieval_scores_and_blind_views() -> None:
    rng = np.random.default_rng(2)
    place_a, place_b = rng.normal(size=(196, 32)), rng.normal(size=(196, 32))
    retrieval = TokenRetrieval()
    views = [place_a, place_b, place_a + 0.1 * rng.normal(size=(196, 32)), np.zeros((196, 32))]
    added = [retrieval.add(i, GREY, EncodedView(t[None])) for i, t in enumerate(views)]
    assert added == [True, True, True, False]
    ids, scores = retrieval.similarities(2)
    np.testing.assert_array_equal(ids, [0, 1])
    assert scores[0] > 0.95 and scores[1] < 0.7 and np.all((scores >= 0) & (scores <= 1))
    assert retrieval.similarities(3)[0].size == 0
    with pytest.raises(KeyError):
        retrieval.similarities(9)
