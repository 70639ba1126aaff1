"""The tracker's two stores: map points (with depth) and candidate corners (waiting for parallax).

Plain arrays side by side, filtered together by `keep(mask)`; every track has an id that stays
the same when a candidate becomes a point, so a keyframe arriving later can find it again.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


class _Rows:
    """Arrays side by side, one row per track: selected or kept together."""

    def selected(self, mask: np.ndarray):
        """A new store of the rows where `mask` is true (fancy indexing: their own copies)."""
        return type(self)(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    def copy(self):
        return self.selected(np.ones(len(self), bool))

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the rows where `mask` is true."""
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name)[mask])


@dataclass
class MapPoints(_Rows):
    """Map points: host keyframe, position in the host's frame, pixel in the previous image, confidence."""

    host: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    conf: np.ndarray = field(default_factory=lambda: np.zeros(0))
    anchored: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.host)

    def extend(
        self, host: int, xyz: np.ndarray, uv: np.ndarray, conf: np.ndarray, anchored: bool, ids: np.ndarray
    ) -> None:
        self.ids = np.concatenate([self.ids, ids])
        self.host = np.concatenate([self.host, np.full(len(xyz), host, np.int64)])
        self.xyz = np.concatenate([self.xyz, xyz])
        self.uv = np.concatenate([self.uv, uv.astype(np.float32)])
        self.conf = np.concatenate([self.conf, conf])
        self.anchored = np.concatenate([self.anchored, np.full(len(xyz), anchored)])


@dataclass
class Candidates(_Rows):
    """Corners waiting for parallax: pixel now, pixel and camera when first seen, age in frames."""

    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    first_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    first_pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    age: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.uv)

    def extend(self, uv: np.ndarray, pose: np.ndarray, ids: np.ndarray) -> None:
        self.ids = np.concatenate([self.ids, ids])
        self.uv = np.concatenate([self.uv, uv.astype(np.float32)])
        self.first_uv = np.concatenate([self.first_uv, uv.astype(np.float64)])
        self.first_pose = np.concatenate([self.first_pose, np.repeat(pose[None], len(uv), axis=0)])
        self.age = np.concatenate([self.age, np.zeros(len(uv), np.int64)])
