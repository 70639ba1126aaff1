"""DBoW2/DBoW3 text vocabularies: parsing, .npz caching, typed errors, trainer round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vista_edge.errors import InputError
from vista_edge.loops import Scoring, Weighting, load_vocabulary, save_vocabulary, train_vocabulary
from vista_edge.loops import vocabulary as vocabulary_module
from vista_edge.loops.bow import lookup_words
from vista_edge.loops.vocabulary import format_vocabulary, parse_vocabulary


def _node(parent: int, leaf: int, byte: int, weight: float) -> str:
    return f"{parent} {leaf} " + " ".join([str(byte)] * 32) + f" {weight}"


# Root -> nodes 1 (bytes 0x00) and 2 (0xFF); 1 -> leaves 3, 4; 2 -> leaves 5, 6. Words 0..3 = nodes 3..6.
TINY = "\n".join(
    [
        "2 2 0 0",
        _node(0, 0, 0, 0),
        _node(0, 0, 255, 0),
        _node(1, 1, 0, 0.5),
        _node(1, 1, 15, 1.5),
        _node(2, 1, 255, 2.0),
        _node(2, 1, 240, 0),
    ]
)


def test_parses_header_and_tree() -> None:
    vocabulary = parse_vocabulary(TINY)
    assert (vocabulary.branching, vocabulary.depth) == (2, 2)
    assert vocabulary.scoring == Scoring.L1 and vocabulary.weighting == Weighting.TF_IDF
    assert vocabulary.n_nodes == 7 and vocabulary.n_words == 4
    np.testing.assert_array_equal(vocabulary.parents, [-1, 0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(vocabulary.children[:3], [[1, 2], [3, 4], [5, 6]])
    np.testing.assert_array_equal(vocabulary.word_of_node, [-1, -1, -1, 0, 1, 2, 3])
    np.testing.assert_array_equal(vocabulary.word_weights, [0.5, 1.5, 2.0, 0.0])
    assert vocabulary.descriptors[4, 0] == 15


def test_descent_follows_the_nearest_child_and_the_first_on_ties() -> None:
    vocabulary = parse_vocabulary(TINY)
    descriptors = np.zeros((5, 32), dtype=np.uint8)
    descriptors[1] = 0x0F  # node 1, then node 4 exactly
    descriptors[2] = 0xF0  # level 1: 4 bits/byte from both 0x00 and 0xFF -> tie -> first child (node 1)
    descriptors[3] = 0x03  # level 2: 2 bits/byte from both 0x00 and 0x0F -> tie -> first child (node 3)
    descriptors[4] = 0xFE
    np.testing.assert_array_equal(lookup_words(vocabulary, descriptors), [0, 1, 0, 0, 2])


def test_format_parse_round_trip_of_a_trained_vocabulary() -> None:
    rng = np.random.default_rng(1)
    sets = [rng.integers(0, 256, size=(60, 32), dtype=np.uint8) for _ in range(5)]
    trained = train_vocabulary(sets, branching=4, depth=3, seed=2)
    back = parse_vocabulary(format_vocabulary(trained))
    for field in ("parents", "descriptors", "children", "word_of_node", "word_weights"):
        np.testing.assert_array_equal(getattr(back, field), getattr(trained, field), err_msg=field)
    assert (back.branching, back.depth, back.scoring, back.weighting) == (4, 3, Scoring.L1, Weighting.TF_IDF)


def test_trained_tree_is_consistent() -> None:
    rng = np.random.default_rng(5)
    sets = [rng.integers(0, 256, size=(80, 32), dtype=np.uint8) for _ in range(6)]
    vocabulary = train_vocabulary(sets, branching=5, depth=3)
    assert vocabulary.children.shape[1] <= 5
    leaves = vocabulary.word_of_node >= 0
    assert np.all(np.isin(np.flatnonzero(leaves), vocabulary.children)) and not np.any(leaves[vocabulary.parents[1:]])
    # IDF: log(N / n_i) with n_i >= 1, so within [0, log N]
    assert np.all((vocabulary.word_weights >= 0) & (vocabulary.word_weights <= np.log(6) + 1e-12))
    # every training descriptor reaches a word; a centre is reached by itself
    words = lookup_words(vocabulary, np.concatenate(sets))
    assert words.min() >= 0 and words.max() < vocabulary.n_words


def test_trainer_rejects_too_few_descriptors() -> None:
    with pytest.raises(InputError, match="fewer than k=10"):
        train_vocabulary([np.zeros((3, 32), np.uint8)])


def test_load_writes_and_reuses_the_npz_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "voc.txt"
    path.write_text(TINY)
    first = load_vocabulary(path)
    assert (tmp_path / "voc.txt.npz").is_file()

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the text was parsed again although the cache is fresh")

    monkeypatch.setattr(vocabulary_module, "parse_vocabulary", refuse)
    cached = load_vocabulary(path)
    np.testing.assert_array_equal(cached.children, first.children)
    np.testing.assert_array_equal(cached.word_weights, first.word_weights)
    monkeypatch.undo()
    path.write_text(TINY.replace(" 0.5\n", " 0.25\n"))  # size changes: the cache is stale
    assert load_vocabulary(path).word_weights[0] == 0.25


def test_cache_dir_and_unwritable_locations(tmp_path: Path) -> None:
    path = tmp_path / "voc.txt"
    path.write_text(TINY)
    cache_dir = tmp_path / "cache"
    load_vocabulary(path, cache_dir=cache_dir)
    assert len(list(cache_dir.glob("voc.txt.*.npz"))) == 1
    blocker = tmp_path / "file_not_dir"
    blocker.write_text("")
    assert load_vocabulary(path, cache_dir=blocker / "sub").n_words == 4  # cache skipped, still loads


def test_save_vocabulary_then_load(tmp_path: Path) -> None:
    vocabulary = parse_vocabulary(TINY)
    save_vocabulary(vocabulary, tmp_path / "out.txt")
    np.testing.assert_array_equal(load_vocabulary(tmp_path / "out.txt").descriptors, vocabulary.descriptors)


def _lines(*replacements: tuple[int, str]) -> str:
    lines = TINY.split("\n")
    for index, text in replacements:
        lines[index] = text
    return "\n".join(lines)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "header 'k L scoring weighting'"),
        ("ORB vocabulary\n", "header 'k L scoring weighting'"),
        ("2 2 0 9\n" + _node(0, 1, 0, 1), "out of range"),
        ("2 2 2 0\n" + _node(0, 1, 0, 1), "CHI_SQUARE is not supported"),
        ("2 2 0 0\n", "no nodes"),
        (_lines((3, _node(1, 1, 0, 0.5) + " 7")), "line 4: expected 35 fields"),
        (_lines((2, "0 0 x" + " 1" * 32)), "line 3: non-numeric"),
        (_lines((3, _node(1, 1, 300, 0.5))), "line 4: expected"),
        (_lines((2, "\n" + _node(0, 0, 255, 0)), (3, _node(1, 1, 300, 0.5))), "line 5: expected"),
        (_lines((3, _node(1, 2, 0, 0.5))), "is_leaf 0/1"),
        (_lines((3, _node(1, 1, 0, -1))), "weight >= 0"),
        (_lines((3, _node(9, 1, 0, 0.5))), "node 3: parent 9 is not an earlier node"),
        (_lines((1, _node(0, 1, 0, 0.5))), "node 1: a leaf has children"),
        (_lines((3, _node(2, 1, 0, 0.5)), (4, _node(2, 1, 0, 0.5))), "node 1: an inner node"),
    ],
)
def test_malformed_vocabularies_raise_one_line_input_errors(text: str, fragment: str) -> None:
    with pytest.raises(InputError, match=fragment) as info:
        parse_vocabulary(text, name="v.txt")
    assert "\n" not in str(info.value)


def test_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        load_vocabulary(tmp_path / "absent.txt")
    binary = tmp_path / "ORBvoc.bin"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(InputError, match="text"):
        load_vocabulary(binary)
