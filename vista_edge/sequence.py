"""Run a `Slam` over a whole recorded sequence, as the official run.py loop does.

The driver owns what a single `Slam` cannot: `flow_stride` restarts the whole sequence in
`stride` mode when flow keyframing yields more than `max_view_num` keyframes, and the time
spent reading frames is charged to the `load` stage. `SequenceRun.slam` is always the
current pipeline, so an interrupted run can still write what it computed.

When plain `flow` (or `stride` without a frame count) passes `max_view_num`, `Slam` stops taking
keyframes, as the official does; the driver still reads the input to its end, so `frames` counts
every frame of the recording and `cap_frame` says where keyframing stopped (None: it never did).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from vista_edge.config import SlamConfig, coerce_config
from vista_edge.frontend import Frontend
from vista_edge.slam import SchedulingPolicy, Slam, StepResult

FrameIterable = Iterable[tuple[np.ndarray, float]]


class SequenceRun:
    """One pass (or two, after a stride restart) of `Slam` over `open_frames()`.

    `open_frames` is called once per pass and yields (rgb_u8, timestamp_s); `on_step`
    receives every `StepResult` with the running `Slam` (progress bars).
    """

    def __init__(
        self,
        frontend: Frontend,
        config: SlamConfig | Mapping[str, Any] | None,
        open_frames: Callable[[], FrameIterable],
        *,
        total_frames: int | None = None,
        on_step: Callable[[Slam, StepResult], None] | None = None,
        retrieval: object | None = None,
    ) -> None:
        self.frontend = frontend
        self.config = coerce_config(config)
        self.open_frames = open_frames
        self.total_frames = total_frames
        self.on_step = on_step
        self.retrieval = retrieval
        self.restarted_in_stride = False
        self.cap_frame: int | None = None
        self.slam = self._new_slam(self.config)

    def _new_slam(self, config: SlamConfig) -> Slam:
        policy = SchedulingPolicy.recorded()  # every keyframe finished inside its step, as run.py
        return Slam(self.frontend, config, policy, total_frames=self.total_frames, retrieval=self.retrieval)

    def run(self) -> Slam:
        """Process every frame, then `finish()`; returns the final `Slam`."""
        self.process_frames()
        self.slam.finish()
        return self.slam

    def process_frames(self) -> Slam:
        """Process every frame without the final PGO (the CLI runs that where a second stop may cut it)."""
        while not self._one_pass():
            self.restarted_in_stride = True
            self.cap_frame = None
            self.slam = self._new_slam(self.config.replace(keyframe_detection="stride"))
        return self.slam

    def _one_pass(self) -> bool:
        """False when the pass must be redone in stride mode."""
        frames = iter(self.open_frames())
        while True:
            clock = self.slam.timer.clock
            start = clock()
            item = next(frames, None)
            if item is None:
                return True
            self.slam.timer.add("load", clock() - start)
            result = self.slam.step(*item)
            if self.on_step is not None:
                self.on_step(self.slam, result)
            if result.needs_stride_restart:
                return False
            if result.stopped and self.cap_frame is None:
                self.cap_frame = result.frame_index
