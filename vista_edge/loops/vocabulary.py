"""DBoW2 / DBoW3 text vocabularies (`ORBvoc.txt`): parse once, cache as .npz, write back.

Text layout: a header `k L scoring weighting`, then one line per tree node after the root,
`parent is_leaf b0 ... b31 weight` (32 descriptor bytes in decimal). Nodes are numbered 1, 2, ...
in line order (the root is node 0 and has no line); leaves become words in the same order.
Parsing ORBvoc.txt (1.08 M nodes) takes seconds, so the arrays are cached in an .npz keyed
by the text file's size and modification time.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import os
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from vista_edge.errors import InputError, OutputError
from vista_edge.loops.orb import DESCRIPTOR_BYTES

logger = logging.getLogger(__name__)

CACHE_VERSION = 1
_FIELDS = 2 + DESCRIPTOR_BYTES + 1  # parent, is_leaf, bytes, weight
NODE_LAYOUT = f"'parent is_leaf <{DESCRIPTOR_BYTES} descriptor bytes> weight'"


class Scoring(IntEnum):
    """DBoW's `ScoringType` codes (header field 3)."""

    L1 = 0
    L2 = 1
    CHI_SQUARE = 2
    KL = 3
    BHATTACHARYYA = 4
    DOT_PRODUCT = 5


class Weighting(IntEnum):
    """DBoW's `WeightingType` codes (header field 4)."""

    TF_IDF = 0
    TF = 1
    IDF = 2
    BINARY = 3


SUPPORTED_SCORING = (Scoring.L1, Scoring.L2, Scoring.DOT_PRODUCT)


@dataclass(frozen=True)
class Vocabulary:
    """A vocabulary tree with `n` nodes (node 0 = root) and `w` words (the leaves).

    `parents` (n,) int32 (-1 for the root); `descriptors` (n, 32) uint8 (root zeros);
    `children` (n, c) int32 child ids in file order, padded with -1; `word_of_node` (n,) int32
    (-1 for inner nodes); `word_weights` (w,) float64 (the IDF weight for TF-IDF; 0 = stop word).
    """

    branching: int
    depth: int
    scoring: Scoring
    weighting: Weighting
    parents: np.ndarray
    descriptors: np.ndarray
    children: np.ndarray
    word_of_node: np.ndarray
    word_weights: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.parents)
        if self.descriptors.shape != (n, DESCRIPTOR_BYTES) or self.descriptors.dtype != np.uint8:
            raise ValueError(f"descriptors must be ({n}, {DESCRIPTOR_BYTES}) uint8, got {self.descriptors.shape}")
        if self.children.ndim != 2 or len(self.children) != n or self.word_of_node.shape != (n,):
            raise ValueError("children and word_of_node must have one row per node")
        if self.word_weights.shape != (int(np.count_nonzero(self.word_of_node >= 0)),):
            raise ValueError("word_weights must have one entry per leaf")

    @property
    def n_words(self) -> int:
        return len(self.word_weights)

    @property
    def n_nodes(self) -> int:
        return len(self.parents)


def load_vocabulary(path: str | Path, *, cache_dir: str | Path | None = None) -> Vocabulary:
    """Load a DBoW2/DBoW3 text vocabulary, using (and refreshing) its .npz cache.

    The cache lies next to the text file (`ORBvoc.txt.npz`) unless `cache_dir` is given; an
    unwritable cache location only costs the re-parse next time.
    """
    path = Path(path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise InputError(f"vocabulary {path} does not exist: pass the path of a DBoW2/DBoW3 text file") from None
    stamp = np.array([CACHE_VERSION, stat.st_size, stat.st_mtime_ns], dtype=np.int64)
    cache = _cache_path(path, None if cache_dir is None else Path(cache_dir))
    cached = _read_cache(cache, stamp)
    if cached is not None:
        return cached
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read vocabulary {path} ({err}): pass a DBoW2/DBoW3 *text* vocabulary") from None
    vocabulary = parse_vocabulary(text, name=str(path))
    _write_cache(cache, stamp, vocabulary)
    return vocabulary


def parse_vocabulary(text: str, *, name: str = "<vocabulary>") -> Vocabulary:
    """Parse the text of a vocabulary; any malformed line raises `InputError` naming it."""
    header, _, body = text.partition("\n")
    branching, depth, scoring, weighting = _parse_header(header, name)
    table = _parse_nodes(body, name)
    parents = np.concatenate([[-1], table[:, 0].astype(np.int64)])
    is_leaf = np.concatenate([[False], table[:, 1] > 0])
    node_ids = np.arange(len(parents))
    bad_parent = np.flatnonzero((parents[1:] < 0) | (parents[1:] >= node_ids[1:]))
    if bad_parent.size:
        raise InputError(f"{name} node {bad_parent[0] + 1}: parent {parents[bad_parent[0] + 1]} is not an earlier node")
    child_counts = np.bincount(parents[1:], minlength=len(parents))
    if np.any(child_counts[is_leaf] > 0):
        raise InputError(f"{name} node {np.flatnonzero(is_leaf & (child_counts > 0))[0]}: a leaf has children")
    childless_inner = np.flatnonzero(~is_leaf & (child_counts == 0))
    if childless_inner.size:
        raise InputError(f"{name} node {childless_inner[0]}: an inner node (is_leaf 0) has no children")
    word_of_node = np.full(len(parents), -1, dtype=np.int32)
    word_of_node[is_leaf] = np.arange(np.count_nonzero(is_leaf), dtype=np.int32)
    return Vocabulary(
        branching=branching,
        depth=depth,
        scoring=scoring,
        weighting=weighting,
        parents=parents.astype(np.int32),
        descriptors=np.vstack([np.zeros((1, DESCRIPTOR_BYTES)), table[:, 2:-1]]).astype(np.uint8),
        children=children_table(parents),
        word_of_node=word_of_node,
        word_weights=table[is_leaf[1:], -1].astype(np.float64),
    )


def format_vocabulary(vocabulary: Vocabulary) -> str:
    """The DBoW2/DBoW3 text of `vocabulary` (what `ORBvoc.txt` looks like)."""
    out = io.StringIO()
    out.write(f"{vocabulary.branching} {vocabulary.depth} {int(vocabulary.scoring)} {int(vocabulary.weighting)}\n")
    weights = np.zeros(vocabulary.n_nodes)
    leaves = vocabulary.word_of_node >= 0
    weights[leaves] = vocabulary.word_weights[vocabulary.word_of_node[leaves]]
    for node in range(1, vocabulary.n_nodes):
        descriptor = " ".join(map(str, vocabulary.descriptors[node].tolist()))
        out.write(f"{vocabulary.parents[node]} {int(leaves[node])} {descriptor} {float(weights[node])!r}\n")
    return out.getvalue()


def save_vocabulary(vocabulary: Vocabulary, path: str | Path) -> None:
    """Write `vocabulary` as DBoW2/DBoW3 text."""
    try:
        Path(path).write_text(format_vocabulary(vocabulary), encoding="ascii")
    except OSError as err:
        raise OutputError(f"cannot write vocabulary {path} ({err.strerror}): choose a writable path") from None


def _parse_header(header: str, name: str) -> tuple[int, int, Scoring, Weighting]:
    fields = header.split()
    try:
        branching, depth, scoring, weighting = (int(field) for field in fields)
    except ValueError:
        raise InputError(
            f"{name} line 1: expected the header 'k L scoring weighting' (4 integers), got {header[:60]!r}; "
            "is this a DBoW2/DBoW3 text vocabulary?"
        ) from None
    if not (0 < branching <= 20 and 1 <= depth <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
        raise InputError(
            f"{name} line 1: header {header.strip()!r} out of range (k 1..20, L 1..10, scoring 0..5, weighting 0..3)"
        )
    if Scoring(scoring) not in SUPPORTED_SCORING:
        raise InputError(
            f"{name}: scoring {Scoring(scoring).name} is not supported; use a vocabulary scored L1 (0), L2 (1) "
            "or DOT_PRODUCT (5)"
        )
    return branching, depth, Scoring(scoring), Weighting(weighting)


def _parse_nodes(body: str, name: str) -> np.ndarray:
    """(n-1, 35) float64 node table; the fast C parser first, a line scan to name the culprit on failure."""
    if not body.strip():
        raise InputError(f"{name} has a header but no nodes: expected lines {NODE_LAYOUT}")
    try:
        table = np.loadtxt(io.StringIO(body), dtype=np.float64, ndmin=2, comments=None)
        if table.shape[1] != _FIELDS or not np.all(np.isfinite(table)):
            raise ValueError
    except ValueError:
        _raise_first_bad_line(body, name)
        raise  # unreachable: the scan above always raises
    integral = table[:, :-1]
    flags_ok = np.isin(table[:, 1], (0.0, 1.0))
    bytes_ok = np.all((table[:, 2:-1] >= 0) & (table[:, 2:-1] <= 255), axis=1)
    ok = np.all(integral == np.round(integral), axis=1) & flags_ok & bytes_ok & (table[:, -1] >= 0)
    if not np.all(ok):
        bad = int(np.flatnonzero(~ok)[0])
        raise InputError(
            f"{name} line {_line_of_node_row(body, bad)}: expected {NODE_LAYOUT} "
            "with is_leaf 0/1, bytes 0..255 and a weight >= 0"
        )
    return table


def _line_of_node_row(body: str, row: int) -> int:
    """File line number of the `row`-th non-blank node line (the header is line 1)."""
    seen = -1
    for number, line in enumerate(body.split("\n"), start=2):
        seen += bool(line.strip())
        if seen == row:
            return number
    return row + 2


def _raise_first_bad_line(body: str, name: str) -> None:
    for number, line in enumerate(body.split("\n"), start=2):
        fields = line.split()
        if not fields:
            continue
        try:
            values = [float(field) for field in fields]
        except ValueError:
            raise InputError(f"{name} line {number}: non-numeric field; node lines are {NODE_LAYOUT}") from None
        if len(values) != _FIELDS:
            raise InputError(
                f"{name} line {number}: expected {_FIELDS} fields {NODE_LAYOUT}, got {len(values)} "
                "(only 32-byte ORB vocabularies are supported)"
            )
        if not all(np.isfinite(values)):
            raise InputError(f"{name} line {number}: NaN or infinite value in {NODE_LAYOUT}")
    raise InputError(f"{name}: unreadable node table; expected lines {NODE_LAYOUT}")


def children_table(parents: np.ndarray) -> np.ndarray:
    """(n, max children) child ids in id order (DBoW's descent order), padded with -1; `parents[0]` is the root's."""
    child_ids = np.arange(1, len(parents))
    order = np.argsort(parents[1:], kind="stable")
    sorted_parents = parents[1:][order]
    slot = np.arange(len(order)) - np.searchsorted(sorted_parents, sorted_parents, side="left")
    width = max(1, int(np.bincount(sorted_parents).max())) if len(order) else 1
    table = np.full((len(parents), width), -1, dtype=np.int32)
    table[sorted_parents, slot] = child_ids[order]
    return table


def _cache_path(path: Path, cache_dir: Path | None) -> Path:
    if cache_dir is None:
        return path.with_name(path.name + ".npz")
    key = hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
    return cache_dir / f"{path.name}.{key}.npz"


def _read_cache(cache: Path, stamp: np.ndarray) -> Vocabulary | None:
    try:
        with np.load(cache) as data:
            if not np.array_equal(data["stamp"], stamp):
                return None
            header = data["header"]
            return Vocabulary(
                branching=int(header[0]),
                depth=int(header[1]),
                scoring=Scoring(int(header[2])),
                weighting=Weighting(int(header[3])),
                parents=data["parents"],
                descriptors=data["descriptors"],
                children=data["children"],
                word_of_node=data["word_of_node"],
                word_weights=data["word_weights"],
            )
    except (OSError, KeyError, ValueError):
        return None


def _write_cache(cache: Path, stamp: np.ndarray, vocabulary: Vocabulary) -> None:
    header = np.array([vocabulary.branching, vocabulary.depth, vocabulary.scoring, vocabulary.weighting])
    partial = cache.with_name(cache.name + f".{os.getpid()}.partial.npz")
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(
            partial,
            stamp=stamp,
            header=header,
            parents=vocabulary.parents,
            descriptors=vocabulary.descriptors,
            children=vocabulary.children,
            word_of_node=vocabulary.word_of_node,
            word_weights=vocabulary.word_weights,
        )
        os.replace(partial, cache)
    except OSError as err:
        logger.warning("vocabulary cache %s not written (%s); the text will be parsed again next time", cache, err)
        with contextlib.suppress(OSError):
            partial.unlink(missing_ok=True)
