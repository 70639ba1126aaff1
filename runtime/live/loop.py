"""The per-frame work of live operation: track, convert, smooth, stream.

`LiveLoop.step(frame)` is all the frame loop does: preprocess the frame to the 224 grey
view, offer it to the keyframe worker (never waiting), fold in finished keyframe updates,
track against the newest keyframe, map the camera pose to the body in the local FRD frame
at the current metric scale, and hand the smoothed sample to every sink.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from runtime.live.frames import LocalFrame, Mounting, invert_rigid, level_rotation, roll_pitch_from_accel
from runtime.live.keyframes import KeyframeUpdate
from runtime.live.pose_stream import Event, PoseStream
from runtime.live.scale import MetricScale, range_ratio
from runtime.live.tracking import FrameTracker, TrackResult
from runtime.outputs.mavlink import FlightControllerState
from runtime.outputs.sample import PoseSample, PoseSink
from runtime.sources.base import Frame
from vista_edge.preprocess import crop_resize, grey

RANGE_MAX_AGE_NS = 500_000_000
RELOCALISE_EVERY = 3  # frames between ORB relocalisation attempts against a waiting keyframe


class KeyframeSource(Protocol):
    """The keyframe worker as the loop sees it (`runtime.live.worker.KeyframeProcess`)."""

    skipped: int

    def offer(self, frame: Frame) -> None: ...

    def poll(self) -> list[KeyframeUpdate]: ...


@dataclass
class LoopStats:
    frames: int = 0
    poses: int = 0
    lost: int = 0
    keyframe_switches: int = 0
    corrections: int = 0
    unscaled_frames: int = 0
    step_seconds: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class PoseRecord:
    """One streamed pose, for the run's `live_poses.tum` and summary."""

    capture_ns: int
    seq: int
    position: np.ndarray
    quat_wxyz: np.ndarray
    quality: int
    reset_counter: int


class LiveLoop:
    """See the module docstring. `fc_state` reads the MAVLink receiver (None without a link)."""

    def __init__(
        self,
        worker: KeyframeSource,
        sinks: Sequence[PoseSink],
        mounting: Mounting,
        metric: MetricScale,
        *,
        fc_state: Callable[[], FlightControllerState] | None = None,
        rangefinder_scale: bool = False,
    ) -> None:
        self.worker = worker
        self.sinks = list(sinks)
        self.mounting = mounting
        self.metric = metric
        self.fc_state = fc_state
        self.rangefinder_scale = rangefinder_scale
        self.tracker = FrameTracker()
        self.stream = PoseStream()
        self.local_frame: LocalFrame | None = None
        self.stats = LoopStats()
        self.records: list[PoseRecord] = []
        self.levelled_from = "none"
        self._candidate: FrameTracker | None = None  # a new keyframe's tracker until it reaches the present
        self._relocalise_tries = 0

    def step(self, frame: Frame) -> PoseSample:
        start = time.perf_counter()
        self.stats.frames += 1
        grey_view = grey(crop_resize(frame.rgb))
        self.worker.offer(frame)
        events: set[Event] = set()
        moved = np.eye(4)  # how this frame's updates moved the current keyframe (world, left-multiplied)
        for update in self.worker.poll():
            event, correction = self._apply(update)
            if event is not None:
                events.add(event)
                moved = correction @ moved
        track = self.tracker.track(grey_view, frame.timestamp_ns)
        # this frame as the previous anchor (the keyframe before its correction) places it
        reference = None if track.lost else invert_rigid(moved) @ track.world_T_cam
        switched = self._switch_keyframe(grey_view, frame.timestamp_ns, track)
        if switched is not None:
            track = switched
            events.add(Event.KEYFRAME_SWITCH)
        sample = self._publish(frame, track, frozenset(events), reference)
        self.stats.step_seconds.append(time.perf_counter() - start)
        return sample

    def _switch_keyframe(self, grey_view: np.ndarray, capture_ns: int, current: TrackResult) -> TrackResult | None:
        """Bring the waiting keyframe to the present; on success switch to it and return its track.

        While the current tracker holds, its pose of this frame seeds the new keyframe's LK:
        one hop, however late the keyframe is. Otherwise (lost, or LK failed) ORB matches
        relocalise against it. A keyframe that does neither waits for the next frame, then
        for the next keyframe.
        """
        candidate = self._candidate
        if candidate is None:
            return None
        probe = None
        if not current.lost:
            candidate.set_keyframe(candidate.target)  # from its corners again (a failed try moved them)
            probe = candidate.track(grey_view, capture_ns, world_T_cam_guess=current.world_T_cam)
        if probe is None or probe.lost:
            self._relocalise_tries += 1
            if self._relocalise_tries % RELOCALISE_EVERY != 1:
                return None  # ORB matching is the costly path: not on every frame
            candidate.set_keyframe(candidate.target)
            probe = candidate.relocalise(grey_view, capture_ns)
        if probe.lost:
            return None
        self._candidate = None
        self.tracker = candidate
        self.stats.keyframe_switches += 1
        return probe

    def _apply(self, update: KeyframeUpdate) -> tuple[Event | None, np.ndarray]:
        """Fold one keyframe update in; the event and world correction when the current keyframe moved."""
        if update.metric_ratio is not None:
            self.metric.add_ratio(update.metric_ratio)
        if update.target is not None:
            candidate = FrameTracker(self.tracker.params)
            candidate.set_keyframe(update.target)
            self._candidate = candidate
            self._relocalise_tries = 0
            self._rangefinder_ratio(update.target.depth, update.target.capture_ns)
        correction = None
        for tracker in (self.tracker, self._candidate):
            current = None if tracker is None else tracker.target
            if current is not None and current.keyframe_id in update.world_T_cam:
                pose = update.world_T_cam[current.keyframe_id]
                if not np.allclose(pose, current.world_T_cam):
                    if tracker is self.tracker:
                        correction = pose @ invert_rigid(current.world_T_cam)
                    tracker.update_keyframe_pose(pose)
        if correction is None:
            return None, np.eye(4)
        self.stats.corrections += 1
        return (Event.LOOP_CLOSURE if update.loop_closure else Event.POSE_GRAPH), correction

    def _rangefinder_ratio(self, depth: np.ndarray, capture_ns: int) -> None:
        if not self.rangefinder_scale or self.fc_state is None:
            return
        state = self.fc_state()
        if state.range_down_m is None or state.range_ns is None:
            return
        if abs(time.monotonic_ns() - state.range_ns) < RANGE_MAX_AGE_NS:
            self.metric.add_ratio(range_ratio(state.range_down_m, depth))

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
        print(
            "vista-edge: warning: no ATTITUDE or IMU to level the start frame: assuming the body is level",
            file=sys.stderr,
        )
        return np.eye(3)

    def _publish(
        self, frame: Frame, track: TrackResult, events: frozenset[Event], reference: np.ndarray | None
    ) -> PoseSample:
        """Stream this frame: its pose, or a quality -1 sample while lost or before the scale is known.

        `reference` (world) is this frame's pose under the previous anchor, when there was one.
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
        self.stats.poses += 1
        self.stats.lost += int(sample.lost)
        for sink in self.sinks:
            sink.submit(sample)
        self.records.append(
            PoseRecord(
                sample.capture_ns,
                sample.seq,
                sample.position_local,
                sample.quat_wxyz_local_body,
                sample.quality,
                sample.reset_counter,
            )
        )
        return sample
