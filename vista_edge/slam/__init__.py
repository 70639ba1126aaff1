"""The ViSTA-SLAM pipeline (`Slam`) and the values it is built from and hands out.

`pipeline` wires the stages; `policy` says when a keyframe's work runs (recorded or live);
`store` keeps each keyframe's own data; `work` queues the deferred units; `passes` decides
which two-view passes enter the graph; `retire` moves old keyframes to a spill; `results`
holds the frozen values returned to callers.
"""

from vista_edge.slam.pipeline import Slam
from vista_edge.slam.policy import SchedulingPolicy
from vista_edge.slam.results import Keyframe, SlamStats, StepResult
from vista_edge.slam.store import KeyframeRecord, KeyframeStore, KeyframeStoreError
from vista_edge.slam.work import WorkKind, WorkQueue, WorkUnit

__all__ = [
    "Keyframe",
    "KeyframeRecord",
    "KeyframeStore",
    "KeyframeStoreError",
    "SchedulingPolicy",
    "Slam",
    "SlamStats",
    "StepResult",
    "WorkKind",
    "WorkQueue",
    "WorkUnit",
]
