"""Place retrieval for loop detection: who looks like view i? Two interchangeable scorers.

`BowRetrieval` is the official one (ORB + DBoW vocabulary, scores in [0, 1]). `TokenRetrieval`
needs no vocabulary: it reuses the encoder tokens every keyframe already has. A view that yields
no descriptor (no ORB keypoint, constant tokens) is stored as absent and never scored, as the
official detector skips views without a BoW vector.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from vista_edge.frontend import EncodedView
from vista_edge.loops.bow import BowIndex, BowVector, transform
from vista_edge.loops.orb import orb_descriptors
from vista_edge.loops.vocabulary import Vocabulary, load_vocabulary


class Retrieval(Protocol):
    """What `LoopDetector` asks of a scorer."""

    def add(self, view_id: int, grey_u8: np.ndarray, encoded_view: EncodedView) -> bool:
        """Describe and store a keyframe; False when it has no descriptor (it will never be scored)."""
        ...

    def similarities(self, view_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(ids, scores) of every other stored view with a descriptor, ids increasing; empty if `view_id` has none."""
        ...


class _Rows:
    """Maps view ids to rows of a retrieval's descriptor store."""

    def __init__(self) -> None:
        self.row_of: dict[int, int | None] = {}
        self.ids: list[int] = []  # by row

    def register(self, view_id: int, has_descriptor: bool) -> int | None:
        if view_id in self.row_of:
            raise ValueError(f"view {view_id} was already added to the loop retrieval")
        row = len(self.ids) if has_descriptor else None
        self.row_of[view_id] = row
        if has_descriptor:
            self.ids.append(view_id)
        return row

    def others(self, view_id: int, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if view_id not in self.row_of:
            raise KeyError(f"view {view_id} was never added to the loop retrieval")
        row = self.row_of[view_id]
        if row is None:
            return np.zeros(0, np.int64), np.zeros(0)
        ids = np.asarray(self.ids, dtype=np.int64)
        keep = np.arange(len(ids)) != row
        order = np.argsort(ids[keep], kind="stable")
        return ids[keep][order], scores[keep][order]


class BowRetrieval:
    """ORB descriptors of the 224 grey view -> DBoW vector -> the vocabulary's score."""

    def __init__(self, vocabulary: Vocabulary) -> None:
        self.vocabulary = vocabulary
        self._orb = cv2.ORB_create()
        self._index = BowIndex(vocabulary.scoring)
        self._vectors: list[BowVector] = []
        self._rows = _Rows()

    @classmethod
    def from_vocabulary(cls, path: str | Path, *, cache_dir: str | Path | None = None) -> BowRetrieval:
        """Load a DBoW2/DBoW3 text vocabulary (e.g. ORBvoc.txt), cached as .npz after the first parse."""
        return cls(load_vocabulary(path, cache_dir=cache_dir))

    def add(self, view_id: int, grey_u8: np.ndarray, encoded_view: EncodedView) -> bool:
        descriptors = orb_descriptors(grey_u8, self._orb)
        vector = transform(self.vocabulary, descriptors) if len(descriptors) else None
        if self._rows.register(view_id, vector is not None) is not None:
            self._index.add(vector)
            self._vectors.append(vector)
        return vector is not None

    def similarities(self, view_id: int) -> tuple[np.ndarray, np.ndarray]:
        row = self._rows.row_of.get(view_id)
        scores = self._index.scores(self._vectors[row]) if row is not None else np.zeros(0)
        return self._rows.others(view_id, scores)


class TokenRetrieval:
    """Vocabulary-free: cosine of pooled encoder tokens, mapped to [0, 1].

    Each view's tokens (any (..., N, C) array, N >= 2) are centred on the view's mean token (the part
    all images share, which would make every view look alike), normalised per token, mean-pooled and
    normalised: a global descriptor of how the view differs from its own average.
    Score = (1 + cos) / 2.
    """

    def __init__(self) -> None:
        self._descriptors = np.zeros((0, 0), dtype=np.float32)
        self._count = 0
        self._rows = _Rows()

    def add(self, view_id: int, grey_u8: np.ndarray, encoded_view: EncodedView) -> bool:
        descriptor = pooled_token_descriptor(encoded_view.tokens)
        if self._rows.register(view_id, descriptor is not None) is not None:
            self._append(descriptor)
        return descriptor is not None

    def similarities(self, view_id: int) -> tuple[np.ndarray, np.ndarray]:
        row = self._rows.row_of.get(view_id)
        stored = self._descriptors[: self._count]
        scores = 0.5 * (1.0 + stored @ stored[row]) if row is not None else np.zeros(0)
        return self._rows.others(view_id, scores.astype(np.float64))

    def _append(self, descriptor: np.ndarray) -> None:
        if self._count and descriptor.shape[0] != self._descriptors.shape[1]:
            raise ValueError(f"token width changed from {self._descriptors.shape[1]} to {descriptor.shape[0]}")
        if self._count == len(self._descriptors):
            grown = np.zeros((max(16, 2 * self._count), descriptor.shape[0]), dtype=np.float32)
            if self._count:
                grown[: self._count] = self._descriptors[: self._count]
            self._descriptors = grown
        self._descriptors[self._count] = descriptor
        self._count += 1


def pooled_token_descriptor(tokens: np.ndarray) -> np.ndarray | None:
    """(C,) unit float32 descriptor of (..., N, C) tokens; None when the tokens carry no contrast."""
    tokens = np.asarray(tokens, dtype=np.float64)  # float64: centring large offsets must not eat the contrast
    if tokens.ndim < 2 or tokens.shape[-2] < 2:
        raise ValueError(f"tokens must be (..., N, C) with N >= 2, got {tokens.shape}")
    flat = tokens.reshape(-1, tokens.shape[-1])
    centred = flat - flat.mean(axis=0)
    norms = np.linalg.norm(centred, axis=1, keepdims=True)
    scale = 1e-6 * max(1.0, float(np.abs(flat).max()))
    if not np.any(norms > scale):
        return None
    pooled = np.where(norms > scale, centred / np.maximum(norms, scale), 0.0).mean(axis=0)
    length = float(np.linalg.norm(pooled))
    if not np.isfinite(length) or length <= 1e-6:
        return None
    return (pooled / length).astype(np.float32)
