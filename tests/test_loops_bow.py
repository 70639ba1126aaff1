"""BoW vectors and scores: DBoW semantics checked against plain per-descriptor reference code."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.loops import Scoring, Weighting, train_vocabulary, transform
from vista_edge.loops.bow import BowIndex, BowVector, hamming, lookup_words, score
from vista_edge.loops.vocabulary import Vocabulary

SEEDS = st.integers(0, 2**32 - 1)


def _vocabulary(seed: int, scoring: Scoring = Scoring.L1, weighting: Weighting = Weighting.TF_IDF) -> Vocabulary:
    rng = np.random.default_rng(seed)
    sets = [rng.integers(0, 256, size=(int(rng.integers(20, 60)), 32), dtype=np.uint8) for _ in range(6)]
    return train_vocabulary(sets, branching=int(rng.integers(2, 6)), depth=3, scoring=scoring, weighting=weighting)


def _reference_word(vocabulary: Vocabulary, descriptor: np.ndarray) -> int:
    """DBoW's descent, one descriptor at a time, bit by bit."""
    node = 0
    while vocabulary.word_of_node[node] < 0:
        best, best_distance = -1, None
        for child in vocabulary.children[node]:
            if child < 0:
                continue
            distance = int(np.unpackbits(descriptor ^ vocabulary.descriptors[child]).sum())
            if best_distance is None or distance < best_distance:
                best, best_distance = int(child), distance
        node = best
    return int(vocabulary.word_of_node[node])


def _dense(vector: BowVector, n_words: int) -> np.ndarray:
    dense = np.zeros(n_words)
    dense[vector.word_ids] = vector.values
    return dense


@settings(max_examples=25, deadline=None)
@given(seed=SEEDS)
def test_vectorised_descent_matches_reference(seed: int) -> None:
    vocabulary = _vocabulary(seed)
    descriptors = np.random.default_rng(seed + 1).integers(0, 256, size=(40, 32), dtype=np.uint8)
    expected = [_reference_word(vocabulary, d) for d in descriptors]
    np.testing.assert_array_equal(lookup_words(vocabulary, descriptors), expected)


@settings(max_examples=25, deadline=None)
@given(a=st.binary(min_size=32, max_size=32), b=st.binary(min_size=32, max_size=32))
def test_hamming_popcount_table(a: bytes, b: bytes) -> None:
    x, y = np.frombuffer(a, np.uint8), np.frombuffer(b, np.uint8)
    assert hamming(x, y) == int(np.unpackbits(x ^ y).sum()) == hamming(y, x)


@settings(max_examples=25, deadline=None)
@given(seed=SEEDS)
def test_tf_idf_l1_vector_and_score(seed: int) -> None:
    vocabulary = _vocabulary(seed)
    rng = np.random.default_rng(seed + 2)
    image_a = rng.integers(0, 256, size=(50, 32), dtype=np.uint8)
    image_b = np.concatenate([image_a[:25], rng.integers(0, 256, size=(25, 32), dtype=np.uint8)])
    a, b = transform(vocabulary, image_a), transform(vocabulary, image_b)
    words = lookup_words(vocabulary, image_a)
    expected = np.bincount(words, weights=vocabulary.word_weights[words], minlength=vocabulary.n_words)
    if expected.sum() > 0:
        np.testing.assert_allclose(_dense(a, vocabulary.n_words), expected / expected.sum(), atol=1e-12)
        assert score(Scoring.L1, a, a) == pytest.approx(1.0)
    assert np.all(a.values > 0) and np.all(np.diff(a.word_ids) > 0)
    dense_a, dense_b = _dense(a, vocabulary.n_words), _dense(b, vocabulary.n_words)
    l1 = 1.0 - 0.5 * np.abs(dense_a - dense_b).sum() if len(a) and len(b) else 0.0
    assert score(Scoring.L1, a, b) == pytest.approx(l1, abs=1e-12)
    assert score(Scoring.L1, a, b) == pytest.approx(score(Scoring.L1, b, a), abs=1e-12)
    assert 0.0 <= score(Scoring.L1, a, b) <= 1.0 + 1e-12


@pytest.mark.parametrize("scoring", [Scoring.L1, Scoring.L2, Scoring.DOT_PRODUCT])
@pytest.mark.parametrize("weighting", list(Weighting))
def test_index_scores_equal_pairwise_scores(scoring: Scoring, weighting: Weighting) -> None:
    vocabulary = _vocabulary(7, scoring, weighting)
    rng = np.random.default_rng(3)
    vectors = [transform(vocabulary, rng.integers(0, 256, size=(30, 32), dtype=np.uint8)) for _ in range(8)]
    index = BowIndex(scoring)
    for vector in vectors:
        index.add(vector)
    for query in vectors:
        expected = [score(scoring, query, other) for other in vectors]
        np.testing.assert_allclose(index.scores(query), expected, atol=1e-12)
    dense = np.stack([_dense(v, vocabulary.n_words) for v in vectors])
    dot = dense @ dense.T
    if scoring == Scoring.L2:
        np.testing.assert_allclose(np.linalg.norm(dense, axis=1), 1.0)
        np.testing.assert_allclose(index.scores(vectors[0]), 1 - np.sqrt(np.maximum(1 - dot[0], 0)), atol=1e-9)
    if scoring == Scoring.DOT_PRODUCT:
        np.testing.assert_allclose(index.scores(vectors[0]), dot[0], atol=1e-12)


def test_binary_weighting_counts_a_word_once() -> None:
    vocabulary = _vocabulary(11, Scoring.DOT_PRODUCT, Weighting.BINARY)
    descriptor = np.random.default_rng(0).integers(0, 256, size=(1, 32), dtype=np.uint8)
    once, thrice = transform(vocabulary, descriptor), transform(vocabulary, np.repeat(descriptor, 3, axis=0))
    np.testing.assert_array_equal(once.values, thrice.values)


def test_empty_vectors_score_zero() -> None:
    vocabulary = _vocabulary(1)
    empty = transform(vocabulary, np.zeros((0, 32), np.uint8))
    assert len(empty) == 0
    index = BowIndex(Scoring.L1)
    index.add(empty)
    np.testing.assert_array_equal(index.scores(empty), [0.0])
