"""Train a DBoW2-style vocabulary tree: hierarchical k-majority clustering of ORB descriptors.

ORBvoc.txt cannot be downloaded here, so vista-edge builds its own from sample images. As in
DBoW2: k-means++ seeding (Hamming distance), assignment to the nearest centre, bitwise-majority
centres, recursion to depth L; leaves are words, weighted by IDF = log(N_images / N_images_with_word).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vista_edge.errors import InputError
from vista_edge.loops.bow import hamming, lookup_words
from vista_edge.loops.orb import DESCRIPTOR_BYTES
from vista_edge.loops.vocabulary import SUPPORTED_SCORING, Scoring, Vocabulary, Weighting, children_table

MAX_ITERATIONS = 15


def train_vocabulary(
    descriptor_sets: Sequence[np.ndarray],
    *,
    branching: int = 10,
    depth: int = 4,
    scoring: Scoring = Scoring.L1,
    weighting: Weighting = Weighting.TF_IDF,
    seed: int = 0,
    on_level: Callable[[int], None] | None = None,
) -> Vocabulary:
    """A vocabulary from per-image (M_i, 32) uint8 ORB descriptor arrays (one array per training image).

    `on_level(level)` is called as the clustering starts each tree level (1..depth), for a progress display.
    """
    if not (1 < branching <= 20 and 1 <= depth <= 10):
        raise InputError(f"vocabulary shape k={branching}, L={depth} is out of range: use 2 <= k <= 20, 1 <= L <= 10")
    if scoring not in SUPPORTED_SCORING:
        raise InputError(f"scoring {scoring.name} is not supported: use L1, L2 or DOT_PRODUCT")
    sets = [np.asarray(d, dtype=np.uint8).reshape(-1, DESCRIPTOR_BYTES) for d in descriptor_sets]
    features = np.concatenate(sets) if sets else np.zeros((0, DESCRIPTOR_BYTES), np.uint8)
    if len(features) < branching:
        raise InputError(
            f"only {len(features)} ORB descriptors to train on, fewer than k={branching}: give more textured images"
        )
    rng = np.random.default_rng(seed)
    parents, descriptors, is_leaf = [-1], [np.zeros(DESCRIPTOR_BYTES, np.uint8)], [False]
    pending = [(0, np.arange(len(features)), 1)]  # (node, member rows, level of its children)
    reported = 0
    while pending:
        node, members, level = pending.pop(0)  # breadth first: levels in order
        if on_level is not None and level > reported:
            reported = level
            on_level(level)
        centres, labels = _k_majority(features[members], branching, rng)
        for cluster, centre in enumerate(centres):
            child = len(parents)
            parents.append(node)
            descriptors.append(centre)
            child_members = members[labels == cluster]
            leaf = level == depth or len(child_members) <= 1
            is_leaf.append(leaf)
            if not leaf:
                pending.append((child, child_members, level + 1))
    return _with_idf_weights(
        branching, depth, scoring, weighting, np.array(parents), np.array(descriptors), np.array(is_leaf), sets
    )


def _k_majority(points: np.ndarray, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cluster (N, 32) descriptors into at most k groups; returns (centres, label per point)."""
    centres = _seed_plus_plus(points, k, rng)
    labels = np.full(len(points), -1)
    for _ in range(MAX_ITERATIONS):
        new_labels = np.argmin(hamming(points[:, None, :], centres[None, :, :]), axis=1)
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        used = np.unique(labels)
        centres = np.stack([_majority(points[labels == c]) for c in used])
        labels = np.searchsorted(used, labels)
    return centres, labels


def _seed_plus_plus(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeds; stops early when every point coincides with a seed."""
    chosen = [int(rng.integers(len(points)))]
    nearest = hamming(points, points[chosen[0]]).astype(np.float64)
    while len(chosen) < k and nearest.sum() > 0:
        pick = int(rng.choice(len(points), p=nearest**2 / np.sum(nearest**2)))
        chosen.append(pick)
        nearest = np.minimum(nearest, hamming(points, points[pick]))
    return points[chosen]


def _majority(points: np.ndarray) -> np.ndarray:
    """Bitwise majority of (N, 32) descriptors (ties set the bit): the binary 'median' centre."""
    bits = np.unpackbits(points, axis=1)
    return np.packbits(2 * bits.sum(axis=0) >= len(points))


def _with_idf_weights(
    branching: int,
    depth: int,
    scoring: Scoring,
    weighting: Weighting,
    parents: np.ndarray,
    descriptors: np.ndarray,
    is_leaf: np.ndarray,
    sets: list[np.ndarray],
) -> Vocabulary:
    n_nodes = len(parents)
    children = children_table(parents)
    word_of_node = np.full(n_nodes, -1, dtype=np.int32)
    word_of_node[is_leaf] = np.arange(np.count_nonzero(is_leaf))
    n_words = int(np.count_nonzero(is_leaf))
    unweighted = Vocabulary(
        branching,
        depth,
        scoring,
        weighting,
        parents.astype(np.int32),
        descriptors,
        children,
        word_of_node,
        np.ones(n_words),
    )
    if weighting in (Weighting.TF, Weighting.BINARY):
        return unweighted
    images_with_word = np.zeros(n_words)
    for descriptors_of_image in sets:
        if len(descriptors_of_image):
            images_with_word[np.unique(lookup_words(unweighted, descriptors_of_image))] += 1
    idf = np.log(len(sets) / np.maximum(images_with_word, 1))
    return Vocabulary(
        branching, depth, scoring, weighting, unweighted.parents, descriptors, children, word_of_node, idf
    )
