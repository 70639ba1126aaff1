"""When `Slam` does a keyframe's work, and in what order: recorded (the official run.py) or live.

A recorded run finishes each keyframe inside `step()`, as the official code does. A live run
must hand tracking a new pointmap before anything else, so it runs the keyframe's first pass
with the newest keyframe and leaves the rest to `Slam.run_deferred()`. Each difference between
the two is one field here, named for what it does, so a test or a benchmark can change one alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from vista_edge.errors import ConfigError

BOOTSTRAP_S = 0.5  # live: a still camera gets its second keyframe (and so its first pointmap) after this
ACTIVE_VIEWS = 60  # keyframes kept in RAM with a spill: the deferred work, the PGO window and the tracker's
LIVE_OUTLIER_ROUNDS = 3  # robust, live: reweighting rounds per (windowed, background) PGO


@dataclass(frozen=True)
class SchedulingPolicy:
    """How a `Slam` schedules keyframe work. The defaults are the recorded (official) schedule.

    `defer_work`: `step()` runs only a keyframe's first pass; its other neighbour passes, loop
    search and PGO wait as work units for `run_deferred()` (else `step()` runs them all).
    `first_pass_with_newest`: a keyframe's first pass is with the newest earlier keyframe, the
    pass that gives tracking its pointmap (else the official order, oldest partner first).
    `cap_at_max_view_num`: `max_view_num` caps stride keyframing and stops the run (flow: restarts
    it in stride) when exceeded; a flight has no such cap.
    `still_camera_keyframe_s`: a second keyframe this many seconds after the first even when the
    camera has not moved, so a drone on its pad gets a pointmap (None: the keyframe rule alone).
    `check_neighbour_cycles`: robust graph: a view's neighbour passes wait for its last one and
    one that disagrees with the others is left out (live passes enter at once: tracking needs the
    first now, and the odometry's `PassCheck` judges them instead).
    `outlier_rounds`: robust graph: reweighting rounds per PGO (None: `OutlierModel`'s default).
    `background_pgo`: every PGO runs in a worker thread and is merged when it has finished.
    `stream_pgo_every`: also a windowed PGO over the last 2x this many keyframes every this many
    (the poses tracking anchors to are optimised ones between the official `pgo_every` runs).
    `active_views`: with a spill, keyframes older than the newest this many move to disk.
    """

    defer_work: bool = False
    first_pass_with_newest: bool = False
    cap_at_max_view_num: bool = True
    still_camera_keyframe_s: float | None = None
    check_neighbour_cycles: bool = True
    outlier_rounds: int | None = None
    background_pgo: bool = False
    stream_pgo_every: int | None = None
    active_views: int = ACTIVE_VIEWS

    def __post_init__(self) -> None:
        for name in ("outlier_rounds", "stream_pgo_every", "active_views"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"SchedulingPolicy {name}={value!r}: use a positive integer")
        wait = self.still_camera_keyframe_s
        if wait is not None and not (isinstance(wait, int | float) and 0.0 <= wait < float("inf")):
            raise ConfigError(f"SchedulingPolicy still_camera_keyframe_s={wait!r}: use seconds >= 0, or None")

    @classmethod
    def recorded(cls, *, background_pgo: bool = False, stream_pgo_every: int | None = None) -> SchedulingPolicy:
        """The official schedule: every keyframe finished inside its `step()`."""
        return cls(background_pgo=background_pgo, stream_pgo_every=stream_pgo_every)

    @classmethod
    def live(cls, *, background_pgo: bool = False, stream_pgo_every: int | None = None) -> SchedulingPolicy:
        """Tracking first: the anchor pass in `step()`, the rest deferred, no keyframe cap."""
        return cls(
            defer_work=True,
            first_pass_with_newest=True,
            cap_at_max_view_num=False,
            still_camera_keyframe_s=BOOTSTRAP_S,
            check_neighbour_cycles=False,
            outlier_rounds=LIVE_OUTLIER_ROUNDS,
            background_pgo=background_pgo,
            stream_pgo_every=stream_pgo_every,
        )
