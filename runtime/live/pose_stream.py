"""Per-frame body poses -> a continuous stream with an honest reset_counter.

Keyframe poses corrected by pose-graph optimisation, a switch to a new keyframe, or a
recovery after a loss move the raw pose of the same instant. The stream keeps an offset
`O` (published = O · raw): at a discontinuity it absorbs the jump into `O` so nothing
moves, then decays `O` back to identity over `blend_s` (small corrections are blended).
A jump above `max_blend_m` (or 10 % of the scene depth, as the network's depth noise scales
with it) or `max_blend_deg`, a recovery after more than `max_gap_s` of loss (relocalisation),
or a forced reset (new metric scale) is published at once and increments `reset_counter`
(mod 256), which tells the EKF to re-anchor rather than fuse a leap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.live.frames import invert_rigid, quat_wxyz, rigid
from runtime.live.tracking import TrackResult
from runtime.outputs.sample import QUALITY_LOST, PoseSample
from vista_edge.geometry import so3

LOST_POSITION_VAR = 100.0  # m^2: "do not fuse" without breaking consumers that reject NaN
LOST_ROTATION_VAR = 1.0  # rad^2


@dataclass(frozen=True)
class StreamParams:
    blend_s: float = 0.5
    max_blend_m: float = 0.15
    max_blend_depth_fraction: float = 0.1  # or this fraction of the scene depth, if larger
    max_blend_deg: float = 6.0
    max_gap_s: float = 0.3  # a loss longer than this ends in a relocalisation: reset, not blend
    velocity_smoothing: float = 0.5  # weight of the newest finite difference
    min_position_std_m: float = 0.01
    min_rotation_std_rad: float = np.deg2rad(0.2)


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
        self.blends = 0
        self._offset = np.eye(4)
        self._last_raw: np.ndarray | None = None
        self._last_published: np.ndarray | None = None
        self._last_ns: int | None = None
        self._velocity_local = np.zeros(3)
        self._angular_body = np.zeros(3)
        self._lost_since_ns: int | None = None

    def _predicted_raw(self, capture_ns: int) -> np.ndarray:
        """The previous raw pose moved on by the current velocity: the same instant's old estimate."""
        predicted = self._last_raw.copy()
        if self._last_ns is not None:
            dt = (capture_ns - self._last_ns) * 1e-9
            predicted[:3, 3] += self._velocity_local * dt
            predicted[:3, :3] = predicted[:3, :3] @ so3.exp(self._angular_body * dt)
        return predicted

    def _absorb(self, raw: np.ndarray, capture_ns: int, force_reset: bool, depth_m: float) -> None:
        jump = raw @ invert_rigid(self._predicted_raw(capture_ns))
        jump_m = float(np.linalg.norm(jump[:3, 3]))
        jump_deg = float(np.degrees(np.linalg.norm(so3.log(jump[:3, :3]))))
        p = self.params
        max_m = max(p.max_blend_m, p.max_blend_depth_fraction * depth_m) if np.isfinite(depth_m) else p.max_blend_m
        if force_reset or jump_m > max_m or jump_deg > p.max_blend_deg:
            self._offset = np.eye(4)
            self.reset_counter = (self.reset_counter + 1) % 256
            self.resets += 1
            self._velocity_local = np.zeros(3)
            self._last_published = None
        else:
            self._offset = self._offset @ invert_rigid(jump)
            self.blends += 1

    def _decay(self, dt_s: float) -> None:
        keep = float(np.exp(-dt_s / self.params.blend_s))
        rotation = so3.exp(so3.log(self._offset[:3, :3]) * keep)
        self._offset = rigid(rotation, self._offset[:3, 3] * keep)

    def update(
        self,
        local_T_body: np.ndarray | None,
        track: TrackResult,
        *,
        capture_ns: int,
        seq: int,
        metric_scale: float,
        discontinuity: bool = False,
        force_reset: bool = False,
    ) -> PoseSample:
        """One frame. `local_T_body` None = tracking lost (or not started): a quality -1 sample."""
        if local_T_body is None:
            if self._lost_since_ns is None:
                self._lost_since_ns = capture_ns
            return self._lost_sample(track, capture_ns, seq)
        lost_ns = 0 if self._lost_since_ns is None else capture_ns - self._lost_since_ns
        relocalised = lost_ns > self.params.max_gap_s * 1e9
        if self._last_ns is not None:
            self._decay(max(capture_ns - self._last_ns, 0) * 1e-9)
        if self._last_raw is not None and (discontinuity or force_reset or self._lost_since_ns is not None):
            self._absorb(local_T_body, capture_ns, force_reset or relocalised, track.median_depth * metric_scale)
        self._lost_since_ns = None
        published = self._offset @ local_T_body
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
            quality=track.quality,
            reset_counter=self.reset_counter,
            keyframe_id=track.keyframe_id,
            tracked_points=track.tracked,
            inliers=track.inliers,
        )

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
