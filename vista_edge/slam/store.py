"""Every keyframe's own data, one record per keyframe, in arrival order (view ids 0, 1, 2, ...).

What a keyframe is in the graph (its nodes, poses, pointmaps) lives in `ViewGraph`; the store
keeps what the pipeline took from the frame: its index and time, the network's 224 view, its
grey image and its encoding, and the pose confidence of its first pass. Records are frozen: the
store replaces a record when its first pass has run or when its arrays move to a spill.

Invariants: view ids are dense; timestamps strictly increase (a repeated or earlier camera time
is moved to the next float after the previous keyframe's, so trajectory times stay monotonic).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from vista_edge.errors import VistaEdgeError
from vista_edge.frontend import EncodedView
from vista_edge.spill import Spilled, resolve


class KeyframeStoreError(VistaEdgeError):
    """A keyframe record was given values of the wrong kind (a bug in the caller)."""


@dataclass(frozen=True)
class KeyframeRecord:
    """One keyframe: `image_rgb` (224, 224, 3) uint8 and `grey` (224, 224) uint8, the network's
    view; `encoded` its encoder output; each may be a `Spilled` handle once retired.
    `timestamp` in seconds; `first_pass_conf` the network's pose confidence of its first pass
    (1.0 for the first keyframe, which defines the world; None until that pass has run).
    """

    frame_index: int
    timestamp: float
    image_rgb: np.ndarray | Spilled
    grey: np.ndarray | Spilled
    encoded: EncodedView | Spilled
    first_pass_conf: float | None = None

    def __post_init__(self) -> None:
        if self.frame_index < 0 or not np.isfinite(self.timestamp):
            raise KeyframeStoreError(
                f"keyframe at frame {self.frame_index}, time {self.timestamp}: "
                "frame indices count from 0 and times must be finite"
            )
        image, grey = self.image_rgb, self.grey
        if isinstance(image, np.ndarray) and (image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8):
            raise KeyframeStoreError(f"keyframe image {image.shape} {image.dtype}: pass (H, W, 3) uint8 RGB")
        if isinstance(grey, np.ndarray) and (grey.ndim != 2 or grey.dtype != np.uint8):
            raise KeyframeStoreError(f"keyframe grey view {grey.shape} {grey.dtype}: pass (H, W) uint8")


class KeyframeStore:
    """The keyframes' records; `store[view]` is one record, `len(store)` the keyframes added."""

    def __init__(self) -> None:
        self._records: list[KeyframeRecord] = []

    def __len__(self) -> int:
        return len(self._records)

    def __getitem__(self, view: int) -> KeyframeRecord:
        return self._records[view]

    def __iter__(self) -> Iterator[KeyframeRecord]:
        return iter(self._records)

    def add(
        self, frame_index: int, timestamp: float, image_rgb: np.ndarray, grey: np.ndarray, encoded: EncodedView
    ) -> int:
        """Append a keyframe; returns its view id. A time not after the last keyframe's moves just past it."""
        if self._records and timestamp <= self._records[-1].timestamp:
            timestamp = float(np.nextafter(self._records[-1].timestamp, np.inf))
        self._records.append(KeyframeRecord(frame_index, timestamp, image_rgb, grey, encoded))
        return len(self._records) - 1

    def set_first_pass_conf(self, view: int, conf: float) -> None:
        self._records[view] = dataclasses.replace(self._records[view], first_pass_conf=float(conf))

    def retire(self, view: int, keep: Callable[[Any], Any]) -> None:
        """Replace the view's encoding, image and grey view by what `keep` makes of them (a spill's handles)."""
        record = self._records[view]
        self._records[view] = dataclasses.replace(
            record, encoded=keep(record.encoded), image_rgb=keep(record.image_rgb), grey=keep(record.grey)
        )

    def encoded(self, view: int) -> EncodedView:
        """The view's encoding, read back from the spill if retired."""
        return resolve(self._records[view].encoded)

    def timestamps(self, count: int | None = None) -> np.ndarray:
        """(N,) float64 times of the first `count` keyframes (all by default)."""
        return np.asarray([r.timestamp for r in self._records[:count]], dtype=np.float64)
