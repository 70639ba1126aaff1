"""What the frame loop publishes, for whoever watches a live run (the live view, the ROS 2 bag).

Watchers subscribe to typed events instead of wrapping the keyframe process or reading the loop's
internals: each frame offered to the keyframe side, each `MapSnapshot` folded in, and each frame's
step with what it computed. Callbacks run in the frame loop's thread: they must be quick (a few
attribute reads and a non-blocking put).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from runtime.keyframes.backend import MapSnapshot
from runtime.sources.base import Frame
from runtime.stream.sample import PoseSample


@dataclass(frozen=True)
class FrameStepped:
    """One frame through the loop: its streamed sample, the tracked camera pose in the SLAM world
    (None while lost), the step's seconds and the keyframe count the loop knows of."""

    frame: Frame
    sample: PoseSample
    world_T_cam: np.ndarray | None
    step_s: float
    keyframes: int


@dataclass
class LiveEvents:
    """Subscribe with `on_*`; the loop publishes with the matching method."""

    _offered: list[Callable[[Frame], None]] = field(default_factory=list)
    _snapshots: list[Callable[[MapSnapshot], None]] = field(default_factory=list)
    _steps: list[Callable[[FrameStepped], None]] = field(default_factory=list)

    def on_offered(self, callback: Callable[[Frame], None]) -> None:
        self._offered.append(callback)

    def on_snapshot(self, callback: Callable[[MapSnapshot], None]) -> None:
        self._snapshots.append(callback)

    def on_step(self, callback: Callable[[FrameStepped], None]) -> None:
        self._steps.append(callback)

    def offered(self, frame: Frame) -> None:
        for callback in self._offered:
            callback(frame)

    def snapshot(self, snapshot: MapSnapshot) -> None:
        for callback in self._snapshots:
            callback(snapshot)

    def stepped(self, step: FrameStepped) -> None:
        for callback in self._steps:
            callback(step)
