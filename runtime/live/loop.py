"""The per-frame work of live operation: track, convert, smooth, stream.

`LiveLoop.step(frame)` is all the frame loop does: preprocess the frame to the 224 grey view,
fold in the keyframe side's newest `MapSnapshot`s (new anchors, corrected Sim(3) poses), track
against the local map, hand over to a newer anchor once it can be found in this frame, offer
the frame to the keyframe process (never waiting; `urgent` when tracking needs a keyframe),
map the camera pose to the body in the local FRD frame at the current metric scale, and hand
the smoothed sample to every sink and to the pose log.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from runtime.keyframes.backend import MapSnapshot
from runtime.live.events import FrameStepped, LiveEvents
from runtime.sources.base import Frame
from runtime.stream.frames import LocalFrame, Mounting, level_rotation, roll_pitch_from_accel
from runtime.stream.pose_stream import Event, PoseStream
from runtime.stream.sample import PoseSample, PoseSink
from runtime.stream.scale import MetricScale, range_ratio
from runtime.tracking.anchor import KeyframeAnchor, TrackResult, transform_pose
from runtime.tracking.live_tracker import LiveTracker
from vista_edge.geometry import sim3

if TYPE_CHECKING:  # the MAVLink extra is optional: a run without a flight controller never imports it
    from runtime.outputs.mavlink import FlightControllerState

log = logging.getLogger(__name__)

RANGE_MAX_AGE_NS = 500_000_000
URGENT_OVERLAP = 0.8  # the newest keyframe's share of the view below this: ask for the next keyframe now


class KeyframeSource(Protocol):
    """The keyframe process as the loop sees it (`runtime.keyframes.process.KeyframeProcess`)."""

    def offer(self, frame: Frame, *, urgent: bool = False) -> None: ...

    def poll(self) -> list[MapSnapshot]: ...


class PoseLog(Protocol):
    """Where every published sample is written as it goes (`runtime.stream.pose_log.PoseLog`)."""

    def write(self, sample: PoseSample, source_ns: int) -> None: ...


@dataclass
class Percentiles:
    """Bounded sample of a quantity (the newest `keep` values) for median / p99 in the summary."""

    keep: int = 20_000
    values: list[float] = field(default_factory=list)

    def add(self, value: float) -> None:
        self.values.append(value)
        if len(self.values) > 2 * self.keep:
            del self.values[: -self.keep]

    def ms(self, q: float) -> float | None:
        return float(np.percentile(np.asarray(self.values[-self.keep :]) * 1e3, q)) if self.values else None


@dataclass
class LoopStats:
    frames: int = 0
    tracked: int = 0
    lost: int = 0
    unscaled_frames: int = 0
    keyframe_switches: int = 0
    anchors_received: int = 0
    corrections: int = 0
    loop_closures: int = 0
    urgent_frames: int = 0
    snapshot_generation: int = 0
    keyframes: int = 0
    step: Percentiles = field(default_factory=Percentiles)
    tracked_latency: Percentiles = field(default_factory=Percentiles)
    anchor_latency: Percentiles = field(default_factory=Percentiles)


class LiveLoop:
    """See the module docstring. `fc_state` reads the flight controller's state (None without a link)."""

    def __init__(
        self,
        worker: KeyframeSource,
        sinks: Sequence[PoseSink],
        mounting: Mounting,
        metric: MetricScale,
        *,
        fc_state: Callable[[], FlightControllerState] | None = None,
        rangefinder_scale: bool = False,
        pose_log: PoseLog | None = None,
        tracker: LiveTracker | None = None,
        events: LiveEvents | None = None,
    ) -> None:
        self.worker = worker
        self.sinks = list(sinks)
        self.mounting = mounting
        self.metric = metric
        self.fc_state = fc_state
        self.rangefinder_scale = rangefinder_scale
        self.pose_log = pose_log
        self.tracker = tracker or LiveTracker()
        self.events = events or LiveEvents()
        self.stream = PoseStream()
        self.local_frame: LocalFrame | None = None
        self.stats = LoopStats()
        self.levelled_from = "none"
        self._loops_merged = 0

    def step(self, frame: Frame) -> PoseSample:
        start = time.perf_counter()
        snapshots = self.worker.poll()  # first: a dead keyframe process raises before the frame counts
        self.stats.frames += 1
        before = self.tracker.alignment.world_T_vo
        events: set[Event] = set()
        for snapshot in snapshots:
            events |= self._apply(snapshot)
            self.events.snapshot(snapshot)
        track = self.tracker.track(frame.rgb, frame.timestamp_ns)
        reference = None
        after = self.tracker.alignment.world_T_vo
        if before is not None and after is not None and events and not track.lost:
            # the pose this frame would have had under the alignment before this frame's keyframes
            reference = transform_pose(before @ sim3.inverse(after), track.world_T_cam)
        # a pass needs overlap: ask early, the next keyframe arrives an anchor's latency later
        urgent = track.lost or self.tracker.overlap() < URGENT_OVERLAP
        self.stats.urgent_frames += int(urgent)
        offered = replace(frame, odometry=self.tracker.odometry_pose())
        self.events.offered(offered)
        self.worker.offer(offered, urgent=urgent)
        sample = self._publish(frame, track, frozenset(events), reference)
        step_s = time.perf_counter() - start
        self.stats.step.add(step_s)
        pose = None if sample.lost else track.world_T_cam
        self.events.stepped(FrameStepped(frame, sample, pose, step_s, self.stats.keyframes))
        return sample

    def _apply(self, snapshot: MapSnapshot) -> set[Event]:
        """Fold one snapshot in; the events that moved the alignment (and so this frame's pose)."""
        self.stats.snapshot_generation = snapshot.generation
        self.stats.keyframes = snapshot.keyframes
        if snapshot.metric_ratio is not None:
            self.metric.add_ratio(snapshot.metric_ratio)
        events: set[Event] = set()
        closed = snapshot.loops_merged > self._loops_merged  # a merged PGO covered a new loop edge
        self.stats.loop_closures += int(closed)
        self._loops_merged = max(self._loops_merged, snapshot.loops_merged)
        if self.tracker.update_poses(snapshot.world_T_keyframes):
            self.stats.corrections += 1
            events.add(Event.LOOP_CLOSURE if closed else Event.POSE_GRAPH)
        if snapshot.anchor is not None:
            self.stats.anchors_received += 1
            aligned = self.tracker.alignment.world_T_vo
            self.tracker.add_anchor(snapshot.anchor)
            self.stats.anchor_latency.add((time.monotonic_ns() - snapshot.anchor.chosen_ns) * 1e-9)
            if self.tracker.alignment.world_T_vo is not aligned:
                self.stats.keyframe_switches += 1
                events.add(Event.KEYFRAME_SWITCH)
            refused = self.tracker.refused.get(snapshot.anchor.keyframe_id)
            if refused is None:
                self._rangefinder_ratio(snapshot.anchor)
            elif len(self.tracker.refused) == 1:
                log.warning(
                    f"keyframe {snapshot.anchor.keyframe_id}: the network's intrinsics give a "
                    f"{refused}, which no camera has: its map is not tracked on and frames go out lost; a random "
                    "or wrong model does this (the bundled tiny model has random weights), export your trained one"
                )
        return events

    def _rangefinder_ratio(self, anchor: KeyframeAnchor) -> None:
        if not self.rangefinder_scale or self.fc_state is None:
            return
        state = self.fc_state()
        if state.range_down_m is None or state.range_ns is None:
            return
        if abs(time.monotonic_ns() - state.range_ns) < RANGE_MAX_AGE_NS:
            scale = float(sim3.scale(anchor.world_T_cam))
            self.metric.add_ratio(range_ratio(state.range_down_m, anchor.depth * scale))

    def _level(self, frame: Frame) -> np.ndarray:
        """local_R_body at start: the FC's ATTITUDE, else the frame's IMU gravity, else as mounted."""
        state = self.fc_state() if self.fc_state is not None else None
        if state is not None and state.attitude is not None:
            self.levelled_from = "attitude"
            return level_rotation(state.attitude.roll_rad, state.attitude.pitch_rad)
        if frame.imu:
            accel_cam = np.mean([sample.accel for sample in frame.imu], axis=0)
            self.levelled_from = "imu"
            return level_rotation(*roll_pitch_from_accel(self.mounting.body_R_cam @ accel_cam))
        log.warning("no ATTITUDE or IMU to level the start frame: assuming the body is level")
        return np.eye(3)

    def _publish(
        self, frame: Frame, track: TrackResult, events: frozenset[Event], reference: np.ndarray | None
    ) -> PoseSample:
        """Stream this frame: its pose, or a quality -1 sample while lost or before the scale is known.

        `reference` (world) is this frame's pose before this frame's corrections and hand-over.
        """
        scale = self.metric.value
        local_T_body = local_reference = None
        if scale is None:
            self.stats.unscaled_frames += int(not track.lost)
        elif not track.lost:
            if self.local_frame is None:
                self.local_frame = LocalFrame(self.mounting, track.world_T_cam, self._level(frame))
            local_T_body = self.local_frame.local_T_body(track.world_T_cam, scale)
            if self.metric.take_reset():
                events = events | {Event.SCALE}
            elif reference is not None and events:
                local_reference = self.local_frame.local_T_body(reference, scale)
        sample = self.stream.update(
            local_T_body,
            track,
            capture_ns=frame.timestamp_ns,
            seq=frame.seq,
            metric_scale=scale or 1.0,
            events=events,
            reference=local_reference,
        )
        for sink in self.sinks:
            sink.submit(sample)
        if sample.lost:
            self.stats.lost += 1
        else:
            self.stats.tracked += 1
            self.stats.tracked_latency.add((time.monotonic_ns() - frame.timestamp_ns) * 1e-9)
        if self.pose_log is not None:
            self.pose_log.write(sample, frame.source_ns if frame.source_ns is not None else frame.timestamp_ns)
        return sample
