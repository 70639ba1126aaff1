"""Loop retrieval cost per keyframe: BoW transform + scoring against 400 keyframes, and vocabulary loading.

Prints the vectorised numbers against baselines measured in the same run: a one-descriptor-at-a-time
tree descent, a one-view-at-a-time scorer, and parsing the text vocabulary vs loading its .npz cache.
Usage: .venv/bin/python benchmarks/bench_loops.py [--levels 6]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from vista_edge.frontend import EncodedView
from vista_edge.loops import TokenRetrieval, load_vocabulary
from vista_edge.loops.bow import BowIndex, hamming, lookup_words, score, transform
from vista_edge.loops.vocabulary import Scoring, Vocabulary, Weighting, children_table, format_vocabulary

DATABASE = 400
FEATURES = 500


def synthetic_vocabulary(branching: int, levels: int, rng: np.random.Generator) -> Vocabulary:
    """A full k^L tree with random node descriptors (ORBvoc.txt is k=10, L=6: 1.1 M nodes)."""
    parents = [-1]
    level_nodes = [0]
    for _ in range(levels):
        next_level = []
        for parent in level_nodes:
            for _ in range(branching):
                next_level.append(len(parents))
                parents.append(parent)
        level_nodes = next_level
    parents = np.array(parents, dtype=np.int32)
    word_of_node = np.full(len(parents), -1, dtype=np.int32)
    word_of_node[level_nodes] = np.arange(len(level_nodes))
    descriptors = rng.integers(0, 256, size=(len(parents), 32), dtype=np.uint8)
    weights = rng.uniform(0.1, 5.0, size=len(level_nodes))
    return Vocabulary(
        branching,
        levels,
        Scoring.L1,
        Weighting.TF_IDF,
        parents,
        descriptors,
        children_table(parents),
        word_of_node,
        weights,
    )


def one_at_a_time_words(vocabulary: Vocabulary, descriptors: np.ndarray) -> np.ndarray:
    words = []
    for descriptor in descriptors:
        node = 0
        while vocabulary.word_of_node[node] < 0:
            children = vocabulary.children[node]
            children = children[children >= 0]
            node = children[np.argmin(hamming(descriptor, vocabulary.descriptors[children]))]
        words.append(vocabulary.word_of_node[node])
    return np.array(words)


def best_of(repeats: int, function) -> float:
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        timings.append(time.perf_counter() - start)
    return min(timings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=6, help="tree depth of the synthetic vocabulary (ORBvoc: 6)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    vocabulary = synthetic_vocabulary(10, args.levels, rng)
    print(f"vocabulary: k=10 L={args.levels}, {vocabulary.n_nodes} nodes, {vocabulary.n_words} words")
    images = [rng.integers(0, 256, size=(FEATURES, 32), dtype=np.uint8) for _ in range(DATABASE + 1)]
    query = images[-1]

    vectorised = best_of(5, lambda: lookup_words(vocabulary, query))
    baseline = best_of(1, lambda: one_at_a_time_words(vocabulary, query))
    assert np.array_equal(lookup_words(vocabulary, query), one_at_a_time_words(vocabulary, query))
    print(
        f"descent of {FEATURES} descriptors: {vectorised * 1e3:.2f} ms vectorised, {baseline * 1e3:.1f} ms "
        f"one at a time -> {baseline / vectorised:.1f}x"
    )

    vectors = [transform(vocabulary, image) for image in images[:DATABASE]]
    index = BowIndex(vocabulary.scoring)
    for vector in vectors:
        index.add(vector)
    query_vector = transform(vocabulary, query)
    index.scores(query_vector)
    vectorised = best_of(5, lambda: index.scores(query_vector))
    baseline = best_of(1, lambda: [score(vocabulary.scoring, query_vector, v) for v in vectors])
    print(
        f"L1 scoring against {DATABASE} keyframes: {vectorised * 1e3:.2f} ms at once, {baseline * 1e3:.1f} ms "
        f"one by one -> {baseline / vectorised:.1f}x"
    )
    per_keyframe = best_of(3, lambda: index.scores(transform(vocabulary, query)))
    print(f"per keyframe (transform + scoring vs {DATABASE}): {per_keyframe * 1e3:.2f} ms")

    tokens = TokenRetrieval()
    for view in range(DATABASE):
        tokens.add(view, None, EncodedView(rng.normal(size=(1, 196, 1024)).astype(np.float32)))
    per_token_keyframe = best_of(5, lambda: tokens.similarities(DATABASE - 1))
    print(f"token retrieval scoring vs {DATABASE} (Ce=1024): {per_token_keyframe * 1e3:.2f} ms")

    small = synthetic_vocabulary(10, min(args.levels, 5), rng)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "voc.txt"
        path.write_text(format_vocabulary(small))
        parse = best_of(1, lambda: load_vocabulary(path, cache_dir=Path(folder) / "fresh" / str(time.time_ns())))
        load_vocabulary(path)
        cached = best_of(3, lambda: load_vocabulary(path))
        size_mb = path.stat().st_size / 1e6
    print(
        f"vocabulary {small.n_nodes} nodes ({size_mb:.0f} MB text): parse {parse:.2f} s, .npz cache "
        f"{cached * 1e3:.0f} ms -> {parse / cached:.0f}x"
    )


if __name__ == "__main__":
    main()
