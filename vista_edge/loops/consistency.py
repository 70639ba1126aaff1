"""Consistency checks before a pass enters the pose graph (PCM-style pairwise consistency).

A wrong pass is confident, so its confidence cannot tell it apart; its disagreement with the
other passes can. Two measurements of the same thing agree when they are both right, and a wrong
one disagrees with all the right ones (Kimera-RPGO's pairwise consistency maximisation, PCM):

- **Neighbour passes.** Each keyframe i has passes with its `neighbor_edge_num` predecessors;
  each places i in the world from that predecessor's pose (`ViewGraph.implied_pose`). Passes
  whose placements agree form a consistent set; with three or more, the largest set, when it is
  the only one of its size and holds at least two, keeps its passes and the others are left out.
- **Loop passes.** A loop (i, j) says how far the current estimate of i has drifted: the world
  correction C = (i as the loop places it) · (i now)⁻¹. Loops between the same two places see
  the same drift, so their corrections agree. A loop is accepted once a loop within `window`
  views agrees with it, or at once when its correction is itself within the threshold (no drift
  to correct: it agrees with the odometry). Unconfirmed loops wait up to `window` keyframes;
  then they are left out.

Agreement needs no unit: rotation in radians, translation as a fraction of the scene depth
(both passes' median depth, in world units), and the thresholds come from the data: `factor`
times the median disagreement of all neighbour-pass pairs seen so far (mostly right ones; a
median survives the wrong ones), never below `floor`. Loops are harder pairs than neighbours:
their threshold is `loop_factor` times the neighbours'.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vista_edge.geometry import sim3, so3

#: Below this many neighbour-pair samples the thresholds are not trusted yet: nothing is left out.
MIN_SAMPLES = 20
#: Most passes of one view a max-clique search looks at (2^n subsets).
MAX_CLIQUE_PASSES = 10


def disagreement(pose_a: np.ndarray, pose_b: np.ndarray, depth: float) -> tuple[float, float]:
    """(rotation angle rad, centre distance / depth) between two Sim(3) placements of one camera."""
    angle = float(so3.angle(sim3.rotation(pose_a) @ sim3.rotation(pose_b).T))
    return angle, float(np.linalg.norm(pose_a[:3, 3] - pose_b[:3, 3])) / max(depth, 1e-12)


def largest_consistent_set(consistent: np.ndarray) -> tuple[int, ...] | None:
    """The unique largest set of mutually consistent items (a max clique of `consistent` (n, n)); None on a tie."""
    n = len(consistent)
    for size in range(n, 0, -1):
        cliques = [
            members
            for members in itertools.combinations(range(n), size)
            if all(consistent[a, b] for a, b in itertools.combinations(members, 2))
        ]
        if cliques:
            return cliques[0] if len(cliques) == 1 else None
    return None


@dataclass
class Thresholds:
    """Agreement thresholds from the median of the neighbour-pair disagreements seen so far."""

    factor: float = 8.0
    loop_factor: float = 3.0
    floor: tuple[float, float] = (np.deg2rad(0.5), 0.005)
    samples: list[tuple[float, float]] = field(default_factory=list)

    def add(self, rotation: float, translation: float) -> None:
        self.samples.append((rotation, translation))

    @property
    def ready(self) -> bool:
        return len(self.samples) >= MIN_SAMPLES

    def limits(self, loop: bool = False) -> np.ndarray:
        """(rotation rad, translation / depth) beyond which two placements disagree."""
        median = np.median(np.asarray(self.samples), axis=0) if self.samples else np.zeros(2)
        limits = np.maximum(self.factor * median, self.floor)
        return limits * (self.loop_factor if loop else 1.0)

    def agree(self, rotation: float, translation: float, loop: bool = False) -> bool:
        rotation_limit, translation_limit = self.limits(loop)
        return rotation <= rotation_limit and translation <= translation_limit


def check_neighbours(placements: Sequence[np.ndarray], depths: Sequence[float], thresholds: Thresholds) -> list[bool]:
    """Which of one view's neighbour passes to keep, from their placements of the view (world Sim(3)).

    Every pairwise disagreement feeds the thresholds. Passes outside the unique largest consistent
    set (of at least two) are left out; with fewer than three passes, a tie, or thresholds not yet
    learnt, all are kept.
    """
    n = len(placements)
    keep = [True] * n
    consistent = np.ones((n, n), dtype=bool)
    measured = []
    for a, b in itertools.combinations(range(n), 2):
        rotation, translation = disagreement(placements[a], placements[b], 0.5 * (depths[a] + depths[b]))
        measured.append((a, b, rotation, translation))
    ready = thresholds.ready
    for a, b, rotation, translation in measured:
        consistent[a, b] = consistent[b, a] = thresholds.agree(rotation, translation)
        thresholds.add(rotation, translation)
    if n < 3 or n > MAX_CLIQUE_PASSES or not ready:
        return keep
    members = largest_consistent_set(consistent)
    if members is None or len(members) < 2:
        return keep
    return [k in members for k in range(n)]


@dataclass(eq=False)
class LoopCandidate:
    """A loop pass waiting for a consistent partner: views, its world correction, depth, the caller's payload."""

    i: int
    j: int
    correction: np.ndarray
    centre: np.ndarray
    depth: float
    payload: object
    confirmed: bool = False


class LoopGate:
    """Holds loop passes until a consistent loop confirms them (or their correction is already small)."""

    def __init__(self, thresholds: Thresholds, window: int) -> None:
        self.thresholds = thresholds
        self.window = window
        self.pending: list[LoopCandidate] = []
        self.rejected = 0

    def offer(self, i: int, j: int, placement: np.ndarray, current: np.ndarray, depth: float, payload: object) -> list:
        """A loop (i, j): `placement` is i as the loop puts it, `current` i now; returns payloads to add now."""
        candidate = LoopCandidate(i, j, placement @ sim3.inverse(current), current[:3, 3].copy(), depth, payload)
        ready = []
        if self._agrees_with_odometry(candidate):
            ready.append(candidate)
        for other in self.pending:
            if abs(other.i - i) <= self.window and self._pairwise(candidate, other):
                for loop in (candidate, other):
                    if not loop.confirmed and loop not in ready:
                        ready.append(loop)
        payloads = [loop.payload for loop in ready]
        for loop in ready:
            loop.confirmed, loop.payload = True, None  # the caller adds it now: let its arrays go
        self.pending.append(candidate)  # confirmed loops stay, to confirm the next ones
        return payloads

    def expire(self, newest_view: int | None = None) -> list[LoopCandidate]:
        """Forget loops older than `window` views (all when `newest_view` is None); returns the unconfirmed ones."""
        old = [loop for loop in self.pending if newest_view is None or newest_view - loop.i > self.window]
        self.pending = [loop for loop in self.pending if loop not in old]
        dropped = [loop for loop in old if not loop.confirmed]
        self.rejected += len(dropped)
        return dropped

    def _agrees_with_odometry(self, loop: LoopCandidate) -> bool:
        moved = loop.correction[:3, :3] @ loop.centre + loop.correction[:3, 3] - loop.centre
        rotation = float(so3.angle(sim3.rotation(loop.correction)))
        return self.thresholds.agree(rotation, float(np.linalg.norm(moved)) / loop.depth, loop=True)

    def _pairwise(self, a: LoopCandidate, b: LoopCandidate) -> bool:
        """Both corrections move a's camera to the same place with the same rotation."""
        rotation = float(so3.angle(sim3.rotation(a.correction) @ sim3.rotation(b.correction).T))
        moved_a = a.correction[:3, :3] @ a.centre + a.correction[:3, 3]
        moved_b = b.correction[:3, :3] @ a.centre + b.correction[:3, 3]
        depth = 0.5 * (a.depth + b.depth)
        return self.thresholds.agree(rotation, float(np.linalg.norm(moved_a - moved_b)) / depth, loop=True)
