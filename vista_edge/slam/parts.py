"""The parts a `Slam` is built from, each made from the config and the scheduling policy.

Imports of the loop and pose-graph packages happen here, only when a run uses them.
"""

from __future__ import annotations

from typing import Any

from vista_edge.config import SlamConfig
from vista_edge.keyframes import FlowKeyframer, Keyframer, StrideKeyframer
from vista_edge.loops.selection import RetrievalRecord
from vista_edge.slam.policy import SchedulingPolicy


def make_keyframer(config: SlamConfig, policy: SchedulingPolicy, total_frames: int | None) -> Keyframer:
    """The official keyframe rule; stride indices capped at `max_view_num` when the policy caps."""
    if config.keyframe_detection == "stride":
        cap = config.max_view_num if policy.cap_at_max_view_num else None
        return StrideKeyframer(config.stride, total_frames, cap)
    return FlowKeyframer(config.flow_thres)


def make_loop_detector(config: SlamConfig, retrieval: object | None) -> tuple[Any, dict]:
    """The loop detector over `retrieval` (None: the one `vocab_path` chooses), and what ran, for the summaries."""
    from vista_edge.loops import LoopDetector
    from vista_edge.loops.selection import choose_retrieval

    if retrieval is None:
        retrieval, record = choose_retrieval(config.vocab_path)
    else:
        record = RetrievalRecord(type(retrieval).__name__, None)  # the caller's own
    detector = LoopDetector(
        retrieval,
        neighbor_edge_num=config.neighbor_edge_num,
        loop_edge_num=config.loop_edge_num,
        loop_dist_min=config.loop_dist_min,
        loop_nms=config.loop_nms,
        loop_cand_thresh_neighbor=config.loop_cand_thresh_neighbor,
    )
    return detector, record.to_json()


def make_outlier_model(config: SlamConfig, policy: SchedulingPolicy) -> Any:
    """The robust PGO's outlier weighting (None: plain least squares, as `robust: false` or `pgo: false`)."""
    if not (config.robust and config.pgo):
        return None
    from vista_edge.posegraph import OutlierModel

    # live: windowed runs come every few keyframes on the robot's cores and each re-weighs
    # its window anyway, so fewer rounds per run
    rounds = policy.outlier_rounds
    return OutlierModel() if rounds is None else OutlierModel(max_rounds=rounds)
