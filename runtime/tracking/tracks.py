"""2D feature tracks: grid-bucketed corners followed frame to frame by checked pyramidal LK.

A track is a corner's pixel in the current frame and a stable id. Tracks live whether or not
they have a 3D point: the map (`local_map`) refers to them by id, so triangulation, anchor
depth and bundle adjustment all meet at the same id. Detection fills only grid cells that
hold too few tracks, so the corners cover the whole image, not just its most textured corner
(ORB-SLAM3 and Basalt bucket for the same reason: a pose from clustered points is ill-posed).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class TrackParams:
    grid: tuple[int, int] = (8, 6)  # cells across, down
    per_cell: int = 5  # corners wanted per cell
    quality_level: float = 0.003
    min_distance_px: float = 8.0
    lk_window: int = 15
    lk_levels: int = 3
    forward_backward_px: float = 1.0
    border_px: int = 4


@dataclass(frozen=True)
class Tracks:
    """The live tracks of one frame: ids (N,) int64 and pixels (N, 2) float32."""

    ids: np.ndarray
    uv: np.ndarray

    @classmethod
    def empty(cls) -> Tracks:
        return cls(np.zeros(0, np.int64), np.zeros((0, 2), np.float32))

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, keep: np.ndarray) -> Tracks:
        return Tracks(self.ids[keep], self.uv[keep])

    def joined(self, other: Tracks) -> Tracks:
        return Tracks(np.concatenate([self.ids, other.ids]), np.concatenate([self.uv, other.uv]))


class Tracker2D:
    """Detects, follows and numbers corners; see the module docstring."""

    def __init__(self, params: TrackParams | None = None) -> None:
        self.params = params or TrackParams()
        self._next_id = 0
        p = self.params
        self._lk = {
            "winSize": (p.lk_window, p.lk_window),
            "maxLevel": p.lk_levels,
            "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 10, 0.03),
        }

    def follow(
        self,
        previous: np.ndarray,
        grey: np.ndarray,
        tracks: Tracks,
        start: np.ndarray | None = None,
        check: np.ndarray | None = None,
    ) -> Tracks:
        """`tracks` of `previous` found in `grey`; `start`: predicted pixels.

        The tracks in `check` (default: all) are forward-backward checked; the caller may leave
        out tracks it checks otherwise (a PnP residual checks tracks with points, at half the
        LK cost).
        """
        if not len(tracks):
            return tracks
        points = tracks.uv.reshape(-1, 1, 2).astype(np.float32)
        flags, guess = 0, None
        if start is not None:
            flags, guess = cv2.OPTFLOW_USE_INITIAL_FLOW, start.reshape(-1, 1, 2).astype(np.float32).copy()
        forward, status, _ = cv2.calcOpticalFlowPyrLK(previous, grey, points, guess, flags=flags, **self._lk)
        forward = forward.reshape(-1, 2)
        keep = status.ravel() == 1
        checked = np.flatnonzero(np.ones(len(tracks), bool) if check is None else check)
        if len(checked):
            # backward from where forward landed (not from the answer): a wrong match does not come back
            back, status_back, _ = cv2.calcOpticalFlowPyrLK(
                grey, previous, forward[checked].reshape(-1, 1, 2), None, **self._lk
            )
            error = np.linalg.norm(back.reshape(-1, 2) - tracks.uv[checked], axis=1)
            keep[checked] &= (status_back.ravel() == 1) & (error < self.params.forward_backward_px)
        keep &= self._inside(forward, grey.shape)
        return Tracks(tracks.ids[keep], forward[keep])

    def replenish(self, grey: np.ndarray, tracks: Tracks) -> Tracks:
        """`tracks` plus new corners in the grid cells that hold fewer than `per_cell`."""
        p = self.params
        height, width = grey.shape
        cols, rows = p.grid
        cell_w, cell_h = width / cols, height / rows
        cell = self._cells(tracks.uv, cell_w, cell_h, cols, rows)
        count = np.bincount(cell, minlength=cols * rows) if len(cell) else np.zeros(cols * rows, int)
        wanting = count < p.per_cell
        if not wanting.any():
            return tracks
        # detect only in the cells that want corners (a mask of whole cells: no per-track drawing)
        row_of = np.minimum((np.arange(height) // cell_h).astype(int), rows - 1)
        col_of = np.minimum((np.arange(width) // cell_w).astype(int), cols - 1)
        mask = wanting.reshape(rows, cols)[row_of[:, None], col_of[None, :]].astype(np.uint8) * 255
        corners = cv2.goodFeaturesToTrack(
            grey,
            maxCorners=4 * p.per_cell * int(wanting.sum()),
            qualityLevel=p.quality_level,
            minDistance=p.min_distance_px,
            mask=mask,
            blockSize=5,
        )
        if corners is None:
            return tracks
        uv = corners.reshape(-1, 2).astype(np.float32)
        uv = uv[self._inside(uv, grey.shape)]
        if len(tracks) and len(uv):  # away from existing tracks
            nearest, _ = cKDTree(tracks.uv).query(uv, distance_upper_bound=p.min_distance_px)
            uv = uv[np.isinf(nearest)]
        if not len(uv):
            return tracks
        new_cell = self._cells(uv, cell_w, cell_h, cols, rows)
        # goodFeaturesToTrack returns strongest first: keep each cell's first (per_cell - count)
        order = np.argsort(new_cell, kind="stable")
        sorted_cells = new_cell[order]
        first = np.searchsorted(sorted_cells, sorted_cells, side="left")
        rank = np.arange(len(order)) - first
        take = order[rank < (p.per_cell - count[sorted_cells])]
        new = Tracks(np.arange(self._next_id, self._next_id + len(take), dtype=np.int64), uv[np.sort(take)])
        self._next_id += len(take)
        return tracks.joined(new)

    def _inside(self, uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        b = self.params.border_px
        return (uv[:, 0] >= b) & (uv[:, 1] >= b) & (uv[:, 0] <= shape[1] - 1 - b) & (uv[:, 1] <= shape[0] - 1 - b)

    @staticmethod
    def _cells(uv: np.ndarray, cell_w: float, cell_h: float, cols: int, rows: int) -> np.ndarray:
        cx = np.clip((uv[:, 0] // cell_w).astype(int), 0, cols - 1)
        cy = np.clip((uv[:, 1] // cell_h).astype(int), 0, rows - 1)
        return cy * cols + cx
