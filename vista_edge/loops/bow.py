"""Bag-of-words vectors: DBoW's tree descent, weighting and scoring, vectorised over all descriptors.

A descriptor descends from the root to a leaf, at each level taking the child at the smallest
Hamming distance (the first one on ties, as DBoW does); the leaf is its word. TF / TF-IDF
vectors sum the word weights, IDF / binary keep one weight per word; vectors are then
normalised as the scoring requires. L1 score = 1 - 0.5 |v - w|_1 = sum(min(v, w)) on normalised
non-negative vectors, in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.loops.vocabulary import Scoring, Vocabulary, Weighting

# Set bits of every 16-bit value: two bytes per lookup halves the work of a byte table (64 KiB, cache resident).
POPCOUNT_U16 = np.array([bin(value).count("1") for value in range(1 << 16)], dtype=np.uint8)


def hamming(a_u8: np.ndarray, b_u8: np.ndarray) -> np.ndarray:
    """Bit distances between broadcastable (..., 32) uint8 descriptor arrays, via a popcount table."""
    difference = np.ascontiguousarray(np.bitwise_xor(a_u8, b_u8))
    return POPCOUNT_U16[difference.view(np.uint16)].sum(axis=-1, dtype=np.int32)


@dataclass(frozen=True)
class BowVector:
    """A sparse BoW vector: `word_ids` (K,) int64 increasing, `values` (K,) float64 > 0."""

    word_ids: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        if self.word_ids.shape != self.values.shape or self.word_ids.ndim != 1:
            raise ValueError("word_ids and values must be (K,) arrays of equal length")

    def __len__(self) -> int:
        return len(self.word_ids)


def lookup_words(vocabulary: Vocabulary, descriptors_u8: np.ndarray) -> np.ndarray:
    """(M,) word id of each (M, 32) descriptor: all descriptors descend the tree together."""
    node = np.zeros(len(descriptors_u8), dtype=np.int64)
    active = np.flatnonzero(vocabulary.word_of_node[node] < 0)
    while active.size:
        children = vocabulary.children[node[active]]  # (A, c)
        distances = hamming(descriptors_u8[active, None, :], vocabulary.descriptors[children])
        distances[children < 0] = np.iinfo(np.int32).max
        node[active] = children[np.arange(active.size), np.argmin(distances, axis=1)]
        active = active[vocabulary.word_of_node[node[active]] < 0]
    return vocabulary.word_of_node[node].astype(np.int64)


def transform(vocabulary: Vocabulary, descriptors_u8: np.ndarray) -> BowVector:
    """The BoW vector of one image's (M, 32) descriptors, as DBoW's `transform` computes it."""
    words = lookup_words(vocabulary, descriptors_u8)
    weights = vocabulary.word_weights[words]
    keep = weights > 0  # zero weight = stop word
    words, weights = words[keep], weights[keep]
    word_ids, first, counts = np.unique(words, return_index=True, return_counts=True)
    summed = vocabulary.weighting in (Weighting.TF, Weighting.TF_IDF)
    values = weights[first] * (counts if summed else 1)  # a word's weight is the same for all its descriptors
    if vocabulary.scoring == Scoring.L1:
        values = values / max(values.sum(), np.finfo(float).tiny)
    elif vocabulary.scoring == Scoring.L2:
        values = values / max(np.sqrt(np.sum(values**2)), np.finfo(float).tiny)
    elif summed and len(values):
        values = values / len(values)  # DBoW divides by the number of distinct words when not normalising
    return BowVector(word_ids, values)


class BowIndex:
    """The BoW vectors of many views, flattened so one query scores against all of them at once."""

    def __init__(self, scoring: Scoring) -> None:
        self.scoring = scoring
        self._vectors: list[BowVector] = []
        self._flat: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._scratch = np.zeros(0)  # dense query values by word id, kept zero between queries

    def __len__(self) -> int:
        return len(self._vectors)

    def add(self, vector: BowVector) -> int:
        """Store `vector`; returns its row in the index."""
        self._vectors.append(vector)
        self._flat = None
        return len(self._vectors) - 1

    def scores(self, query: BowVector) -> np.ndarray:
        """(rows,) score of `query` against every stored vector."""
        if self._flat is None:
            self._flat = _flatten(self._vectors)
        word_ids, values, rows = self._flat
        if len(query) == 0 or len(word_ids) == 0:
            return np.zeros(len(self._vectors))
        top = int(max(word_ids.max(), query.word_ids.max())) + 1
        if len(self._scratch) < top:
            self._scratch = np.zeros(top)
        self._scratch[query.word_ids] = query.values
        try:
            mine = self._scratch[word_ids]  # 0 where the query lacks the word
        finally:
            self._scratch[query.word_ids] = 0.0
        return _combine(self.scoring, mine, values, rows, len(self._vectors))


def score(scoring: Scoring, a: BowVector, b: BowVector) -> float:
    """DBoW's score of two vectors of the same vocabulary."""
    common, a_at, b_at = np.intersect1d(a.word_ids, b.word_ids, assume_unique=True, return_indices=True)
    rows = np.zeros(len(common), dtype=np.int64)
    return float(_combine(scoring, a.values[a_at], b.values[b_at], rows, 1)[0])


def _flatten(vectors: list[BowVector]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not vectors:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64)
    rows = np.repeat(np.arange(len(vectors)), [len(v) for v in vectors])
    return np.concatenate([v.word_ids for v in vectors]), np.concatenate([v.values for v in vectors]), rows


def _combine(scoring: Scoring, mine: np.ndarray, theirs: np.ndarray, rows: np.ndarray, n_rows: int) -> np.ndarray:
    """Per-row score from aligned word values (a 0 on either side means the word is not shared)."""
    if scoring == Scoring.L1:
        return np.bincount(rows, weights=np.minimum(mine, theirs), minlength=n_rows)
    dot = np.bincount(rows, weights=mine * theirs, minlength=n_rows)
    if scoring == Scoring.L2:
        return 1.0 - np.sqrt(np.maximum(1.0 - dot, 0.0))
    return dot
