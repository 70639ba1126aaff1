"""Per-frame body poses -> a continuous stream with a rare, honest reset_counter.

A flight controller's EKF treats every `reset_counter` increment as a discontinuity, so the
stream resets only for genuine ones. Everything else that moves the raw pose of the same
instant — a switch to a new keyframe (its SLAM pose disagrees with the tracked pose by the
network's noise), a pose-graph correction of the keyframe, a recovery after a short loss —
is absorbed into an offset so that nothing moves at that frame, and the offset then decays
to zero at a bounded rate: exponentially with `blend_time_s`, but never faster than
`max_blend_speed_m_s` in position and `max_blend_rate_deg_s` in attitude. The offset is kept
as (position difference, attitude difference about the body), so decaying a rotation never
swings the position around the origin.

Only these events increment `reset_counter` (mod 256), and the pose is then published as is:
- `Event.SCALE`: a metric-scale re-estimate (every position changes by a factor);
- `Event.LOOP_CLOSURE`: a pose-graph correction after a loop closure whose jump exceeds
  `reset_m` (or `reset_depth_fraction` of the scene depth) or `reset_deg`;
- a relocalisation: tracking back after more than `max_gap_s` of loss, with a jump beyond
  the same limits (measured against the last pose moved on by the last velocity);
- a blended offset beyond `max_offset_m` / `max_offset_deg` (corrections arriving faster
  than they decay: the stream no longer says where SLAM is, so it re-anchors).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from runtime.stream.frames import quat_wxyz
from runtime.stream.sample import QUALITY_LOST, PoseSample
from runtime.tracking.anchor import TrackResult
from vista_edge.geometry import se3, so3

LOST_POSITION_VAR = 100.0  # m^2: "do not fuse" without breaking consumers that reject NaN
LOST_ROTATION_VAR = 1.0  # rad^2


class Event(enum.Enum):
    """Why this frame's raw pose may differ from what the previous anchor would have given."""

    KEYFRAME_SWITCH = "keyframe_switch"  # blended
    POSE_GRAPH = "pose_graph"  # blended
    LOOP_CLOSURE = "loop_closure"  # reset when large
    SCALE = "scale"  # always a reset


@dataclass(frozen=True)
class StreamParams:
    blend_time_s: float = 0.5  # time constant of the offset's decay
    max_blend_speed_m_s: float = 0.25  # the decay never moves the published position faster than this
    max_blend_rate_deg_s: float = 5.0  # ... nor turns the published attitude faster than this
    reset_m: float = 0.15  # a loop closure or relocalisation jumping more than this resets
    reset_depth_fraction: float = 0.1  # or this fraction of the scene depth, if larger
    reset_deg: float = 6.0
    max_offset_m: float = 1.5  # a blended offset beyond this re-anchors the stream
    max_offset_deg: float = 25.0
    max_gap_s: float = 0.3  # a loss longer than this ends in a relocalisation
    max_speed_m_s: float = 20.0  # a tracked frame moving faster than this is implausible: not sent as good
    max_rate_deg_s: float = 720.0  # ... or turning faster than this
    good_reprojection_px: float = 1.0  # quality falls as the inliers' RMS error grows beyond this
    velocity_smoothing: float = 0.5  # weight of the newest finite difference
    min_position_std_m: float = 0.01
    min_rotation_std_rad: float = np.deg2rad(0.2)


@dataclass
class Offset:
    """published position = raw + `position`; published attitude = `rotation` · raw attitude."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def apply(self, raw: np.ndarray) -> np.ndarray:
        return se3.from_rotation_translation(self.rotation @ raw[:3, :3], raw[:3, 3] + self.position)

    def size(self) -> tuple[float, float]:
        """(metres, degrees)."""
        return float(np.linalg.norm(self.position)), float(np.degrees(so3.angle(self.rotation)))


def _shrink(vector: np.ndarray, keep: float, max_step: float) -> np.ndarray:
    """`vector` scaled by `keep`, but shortened by at most `max_step`."""
    length = float(np.linalg.norm(vector))
    if length == 0.0:
        return vector
    return vector * (max(length * keep, length - max_step) / length)


def pose_jump(new: np.ndarray, old: np.ndarray) -> tuple[float, float]:
    """(metres, degrees) between two poses of the same instant."""
    metres = float(np.linalg.norm(new[:3, 3] - old[:3, 3]))
    return metres, float(np.degrees(so3.angle(new[:3, :3] @ old[:3, :3].T)))


def pose_covariance(track: TrackResult, metric_scale: float, params: StreamParams) -> np.ndarray:
    """6x6 (x, y, z, roll, pitch, yaw) covariance from tracking quality and network confidence.

    The angular error of one bearing is ~ reprojection / focal; PnP averages it over the
    inliers (1/sqrt(n)); a position error is that angle times the scene depth. The network's
    confidence at the inliers (>= 1, ~5 for well-textured pixels) scales it: a confident
    pointmap has accurate depth.
    """
    bearing_rad = max(track.reprojection_px, 0.3) / track.focal_px
    confidence_gain = float(np.clip(np.sqrt(3.0 / max(track.mean_conf, 1.0)), 0.5, 2.0))
    angle = bearing_rad * np.sqrt(6.0 / track.inliers) * confidence_gain
    position_std = max(angle * track.median_depth * metric_scale, params.min_position_std_m)
    rotation_std = max(angle, params.min_rotation_std_rad)
    return np.diag([position_std**2] * 3 + [rotation_std**2] * 3)


class PoseStream:
    """Turns per-frame `local_T_body` poses into `PoseSample`s; see the module docstring."""

    def __init__(self, params: StreamParams | None = None) -> None:
        self.params = params or StreamParams()
        self.reset_counter = 0
        self.resets = 0
        self.reset_reasons: dict[str, int] = {}
        self.blends = 0
        self.implausible = 0
        self._offset = Offset()
        self._last_raw: np.ndarray | None = None
        self._last_published: np.ndarray | None = None
        self._last_ns: int | None = None
        self._velocity_local = np.zeros(3)
        self._angular_body = np.zeros(3)
        self._lost_since_ns: int | None = None

    @property
    def offset(self) -> tuple[float, float]:
        """The blended correction still to be paid back (metres, degrees)."""
        return self._offset.size()

    def _predicted_raw(self, capture_ns: int) -> np.ndarray:
        """The previous raw pose moved on by the current velocity: the same instant's old estimate."""
        predicted = self._last_raw.copy()
        dt = (capture_ns - self._last_ns) * 1e-9
        predicted[:3, 3] += self._velocity_local * dt
        predicted[:3, :3] = predicted[:3, :3] @ so3.exp(self._angular_body * dt)
        return predicted

    def _reset_reason(
        self, jump: tuple[float, float], events: frozenset[Event], relocalised: bool, depth_m: float
    ) -> str | None:
        """Why this jump must reset the stream (see the module docstring), None to blend it."""
        p = self.params
        limit_m = max(p.reset_m, p.reset_depth_fraction * depth_m) if np.isfinite(depth_m) else p.reset_m
        large = jump[0] > limit_m or jump[1] > p.reset_deg
        if Event.SCALE in events:
            return "scale"
        if relocalised and large:
            return "relocalisation"
        if Event.LOOP_CLOSURE in events and large:
            return "loop_closure"
        return None

    def _absorb(
        self, raw: np.ndarray, reference: np.ndarray, events: frozenset[Event], relocalised: bool, depth_m: float
    ) -> None:
        """Re-anchor the offset so this frame publishes what `reference` would have, or reset."""
        reason = self._reset_reason(pose_jump(raw, reference), events, relocalised, depth_m)
        if reason is None:
            target = self._offset.apply(reference)
            offset = Offset(target[:3, 3] - raw[:3, 3], target[:3, :3] @ raw[:3, :3].T)
            metres, degrees = offset.size()
            if metres <= self.params.max_offset_m and degrees <= self.params.max_offset_deg:
                self._offset = offset
                self.blends += 1
                return
            reason = "offset_limit"
        self._offset = Offset()
        self.reset_counter = (self.reset_counter + 1) % 256
        self.resets += 1
        self.reset_reasons[reason] = self.reset_reasons.get(reason, 0) + 1
        self._velocity_local = np.zeros(3)
        self._angular_body = np.zeros(3)
        self._last_published = None

    def _decay(self, dt_s: float) -> None:
        p = self.params
        keep = float(np.exp(-dt_s / p.blend_time_s))
        position = _shrink(self._offset.position, keep, p.max_blend_speed_m_s * dt_s)
        rotvec = _shrink(so3.log(self._offset.rotation), keep, np.radians(p.max_blend_rate_deg_s) * dt_s)
        self._offset = Offset(position, so3.exp(rotvec))

    def update(
        self,
        local_T_body: np.ndarray | None,
        track: TrackResult,
        *,
        capture_ns: int,
        seq: int,
        metric_scale: float,
        events: frozenset[Event] = frozenset(),
        reference: np.ndarray | None = None,
    ) -> PoseSample:
        """One frame. `local_T_body` None = tracking lost (or not started): a quality -1 sample.

        `events` say why the raw pose may have jumped at this frame; `reference` is this frame's
        pose as the previous anchor gives it (before the keyframe switch or correction), None
        to measure the jump against the last pose moved on by the last velocity.
        """
        if local_T_body is None:
            if self._lost_since_ns is None:
                self._lost_since_ns = capture_ns
            return self._lost_sample(track, capture_ns, seq)
        recovering = self._lost_since_ns is not None
        if not recovering and not events and self._implausible(local_T_body, capture_ns):
            # one frame's glitch goes out as lost; if tracking stays there, the next frame is a relocalisation
            self.implausible += 1
            self._lost_since_ns = capture_ns
            return self._lost_sample(track, capture_ns, seq)
        relocalised = recovering and capture_ns - self._lost_since_ns > self.params.max_gap_s * 1e9
        if self._last_ns is not None:
            self._decay(max(capture_ns - self._last_ns, 0) * 1e-9)
        if self._last_raw is not None and (events or recovering):
            if reference is None or recovering:
                reference = self._predicted_raw(capture_ns)
            self._absorb(local_T_body, reference, frozenset(events), relocalised, track.median_depth * metric_scale)
        self._lost_since_ns = None
        published = self._offset.apply(local_T_body)
        self._update_velocity(published, capture_ns)
        self._last_raw, self._last_published, self._last_ns = local_T_body, published, capture_ns
        body_R_local = published[:3, :3].T
        velocity_var = (self._position_std(track, metric_scale) * 2.0 * 30.0) ** 2  # two poses, ~30 Hz
        return PoseSample(
            capture_ns=capture_ns,
            seq=seq,
            position_local=published[:3, 3].copy(),
            quat_wxyz_local_body=quat_wxyz(published[:3, :3]),
            velocity_body=body_R_local @ self._velocity_local,
            angular_velocity_body=self._angular_body.copy(),
            pose_covariance=pose_covariance(track, metric_scale, self.params),
            velocity_covariance=np.eye(3) * velocity_var,
            quality=self._quality(track),
            reset_counter=self.reset_counter,
            keyframe_id=track.keyframe_id,
            tracked_points=track.tracked,
            inliers=track.inliers,
        )

    def _implausible(self, local_T_body: np.ndarray, capture_ns: int) -> bool:
        """Faster than a vehicle flies or turns since the last tracked frame (SLAM units count as metres)."""
        if self._last_raw is None or self._last_ns is None or capture_ns <= self._last_ns:
            return False
        dt = (capture_ns - self._last_ns) * 1e-9
        metres, degrees = pose_jump(local_T_body, self._last_raw)
        return metres / dt > self.params.max_speed_m_s or degrees / dt > self.params.max_rate_deg_s

    def _quality(self, track: TrackResult) -> int:
        """Tracking's quality (inlier count and share), lowered by the inliers' reprojection error."""
        error = max(track.reprojection_px, self.params.good_reprojection_px)
        return int(np.clip(round(track.quality * self.params.good_reprojection_px / error), 1, 100))

    def _position_std(self, track: TrackResult, metric_scale: float) -> float:
        return float(np.sqrt(pose_covariance(track, metric_scale, self.params)[0, 0]))

    def _update_velocity(self, published: np.ndarray, capture_ns: int) -> None:
        if self._last_published is None or self._last_ns is None or capture_ns <= self._last_ns:
            return
        dt = (capture_ns - self._last_ns) * 1e-9
        w = self.params.velocity_smoothing
        velocity = (published[:3, 3] - self._last_published[:3, 3]) / dt
        self._velocity_local = w * velocity + (1 - w) * self._velocity_local
        angular = so3.log(self._last_published[:3, :3].T @ published[:3, :3]) / dt
        self._angular_body = w * angular + (1 - w) * self._angular_body

    def _lost_sample(self, track: TrackResult, capture_ns: int, seq: int) -> PoseSample:
        """The last published pose (the origin before any), quality -1 and a do-not-fuse covariance."""
        last = self._last_published if self._last_published is not None else np.eye(4)
        return PoseSample(
            capture_ns=capture_ns,
            seq=seq,
            position_local=last[:3, 3].copy(),
            quat_wxyz_local_body=quat_wxyz(last[:3, :3]),
            velocity_body=np.zeros(3),
            angular_velocity_body=np.zeros(3),
            pose_covariance=np.diag([LOST_POSITION_VAR] * 3 + [LOST_ROTATION_VAR] * 3),
            velocity_covariance=np.eye(3) * LOST_POSITION_VAR,
            quality=QUALITY_LOST,
            reset_counter=self.reset_counter,
            keyframe_id=track.keyframe_id,
            tracked_points=track.tracked,
            inliers=track.inliers,
        )
