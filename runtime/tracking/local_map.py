"""The odometry's local map: a window of keyframes and the points their tracks see.

A value object: every change (a keyframe in, points triangulated, a bundle adjustment, a cull)
builds a new `LocalMap`, so a half-applied update can never be tracked on. Points are keyed by
the id of the 2D track that observes them (`tracks.Tracks`); a keyframe records which tracks it
saw and where, which is the observation history triangulation and bundle adjustment use.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Keyframe:
    """One odometry keyframe: its pose (camera-from-world, odometry units) and its observations."""

    index: int
    capture_ns: int
    cam_T_world: np.ndarray
    ids: np.ndarray  # (N,) track ids seen
    uv: np.ndarray  # (N, 2) where


@dataclass(frozen=True)
class LocalMap:
    """Keyframes oldest first; points (P, 3) of the tracks `point_ids` (sorted); `weak`: depth guessed."""

    keyframes: tuple[Keyframe, ...]
    point_ids: np.ndarray
    points: np.ndarray
    weak: np.ndarray

    @classmethod
    def start(cls, keyframes: tuple[Keyframe, ...], ids: np.ndarray, points: np.ndarray) -> LocalMap:
        order = np.argsort(ids)
        return cls(keyframes, ids[order], points[order], np.zeros(len(ids), bool))

    def __len__(self) -> int:
        return len(self.point_ids)

    def lookup(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(has, row): which of `ids` have a point, and its row (valid where `has`)."""
        row = np.searchsorted(self.point_ids, ids)
        row = np.minimum(row, max(len(self.point_ids) - 1, 0))
        has = (self.point_ids[row] == ids) if len(self.point_ids) else np.zeros(len(ids), bool)
        return has, row

    def with_points(self, ids: np.ndarray, points: np.ndarray, weak: np.ndarray | None = None) -> LocalMap:
        """Points added or replaced (by track id)."""
        weak = np.zeros(len(ids), bool) if weak is None else weak
        keep = ~np.isin(self.point_ids, ids)
        all_ids = np.concatenate([self.point_ids[keep], ids])
        order = np.argsort(all_ids)
        return replace(
            self,
            point_ids=all_ids[order],
            points=np.concatenate([self.points[keep], points])[order],
            weak=np.concatenate([self.weak[keep], weak])[order],
        )

    def keep_points(self, keep: np.ndarray) -> LocalMap:
        return replace(self, point_ids=self.point_ids[keep], points=self.points[keep], weak=self.weak[keep])

    def with_keyframe(self, keyframe: Keyframe, window: int) -> LocalMap:
        return replace(self, keyframes=(*self.keyframes, keyframe)[-window:])

    def with_poses(self, cam_T_world: np.ndarray) -> LocalMap:
        """Every keyframe's pose replaced ((K, 4, 4), oldest first)."""
        keyframes = tuple(replace(kf, cam_T_world=pose) for kf, pose in zip(self.keyframes, cam_T_world, strict=True))
        return replace(self, keyframes=keyframes)

    def observations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(keyframe position, track id, uv) of every keyframe observation, concatenated."""
        view = np.concatenate([np.full(len(kf.ids), k) for k, kf in enumerate(self.keyframes)])
        ids = np.concatenate([kf.ids for kf in self.keyframes])
        uv = np.concatenate([kf.uv for kf in self.keyframes]).astype(np.float64)
        return view, ids, uv

    def seen_by_window(self) -> np.ndarray:
        """Which points some window keyframe observes (the rest have left the map)."""
        return np.isin(self.point_ids, np.concatenate([kf.ids for kf in self.keyframes]))
