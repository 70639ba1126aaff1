"""The official ViSTA-SLAM loop candidate logic (OFFICIAL_FACTS §7) over any `Retrieval`.

For a new view i: tau = the lowest score against the `loop_cand_thresh_neighbor` views before it
(1.0 if none is scorable). Scanning j from f - 1 down to 0 with f = max(0, i - neighbor_edge_num)
and `last = f`, view j is a candidate when `last - j > loop_nms`, `i - j > loop_dist_min` and
score(i, j) > tau; then `last = j`, which suppresses its close neighbours. Candidates are ranked by
score and the best `loop_edge_num` returned. The caller still verifies each candidate by the
network's pose confidence (rel_pose_thres) before adding an edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_edge.errors import ConfigError
from vista_edge.frontend import EncodedView
from vista_edge.loops.retrieval import Retrieval


@dataclass(frozen=True)
class LoopCandidate:
    view_id: int
    score: float


class LoopDetector:
    """Feed every keyframe with `add_keyframe`, then ask `candidates(view_id)` for loop partners."""

    def __init__(
        self,
        retrieval: Retrieval,
        *,
        neighbor_edge_num: int = 3,
        loop_edge_num: int = 3,
        loop_dist_min: int = 40,
        loop_nms: int = 40,
        loop_cand_thresh_neighbor: int = 5,
    ) -> None:
        settings = {
            "neighbor_edge_num": neighbor_edge_num,
            "loop_edge_num": loop_edge_num,
            "loop_dist_min": loop_dist_min,
            "loop_nms": loop_nms,
            "loop_cand_thresh_neighbor": loop_cand_thresh_neighbor,
        }
        for key, value in settings.items():
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ConfigError(f"{key} must be an integer >= 0, got {value!r}: fix the loop settings")
        self.retrieval = retrieval
        self.neighbor_edge_num = int(neighbor_edge_num)
        self.loop_edge_num = int(loop_edge_num)
        self.loop_dist_min = int(loop_dist_min)
        self.loop_nms = int(loop_nms)
        self.loop_cand_thresh_neighbor = int(loop_cand_thresh_neighbor)
        self._last_id = -1

    def add_keyframe(self, view_id: int, grey_u8: np.ndarray, encoded_view: EncodedView) -> None:
        """Describe keyframe `view_id` (ids increase; the SLAM view index) from its 224 grey image and tokens."""
        if view_id <= self._last_id:
            raise ValueError(f"keyframe ids must increase: got {view_id} after {self._last_id}")
        self.retrieval.add(view_id, grey_u8, encoded_view)
        self._last_id = view_id

    def candidates(self, view_id: int) -> list[int]:
        """Up to `loop_edge_num` loop partners of `view_id` among earlier keyframes, best first."""
        return [candidate.view_id for candidate in self.ranked_candidates(view_id)[: self.loop_edge_num]]

    def ranked_candidates(self, view_id: int) -> list[LoopCandidate]:
        """Every candidate that passes the threshold and suppression, with its score, best first."""
        ids, scores = self.retrieval.similarities(view_id)
        earlier = ids < view_id
        score_of = dict(zip(ids[earlier].tolist(), scores[earlier].tolist(), strict=True))
        neighbours = [
            score_of[j] for j in range(max(0, view_id - self.loop_cand_thresh_neighbor), view_id) if j in score_of
        ]
        tau = min(neighbours) if neighbours else 1.0
        last = farthest_neighbour = max(0, view_id - self.neighbor_edge_num)
        found: list[LoopCandidate] = []
        for j in sorted((j for j in score_of if j < farthest_neighbour), reverse=True):
            if last - j > self.loop_nms and view_id - j > self.loop_dist_min and score_of[j] > tau:
                found.append(LoopCandidate(j, score_of[j]))
                last = j
        return sorted(found, key=lambda candidate: candidate.score, reverse=True)
