"""Camera → body FRD → levelled local FRD: the frames a flight controller fuses.

ViSTA-SLAM's world is the first keyframe's camera frame (x right, y down, z forward),
with an arbitrary scale and no notion of gravity. The flight controller wants the body
(FRD) pose in a local frame whose z points down. `Mounting` says how the camera sits on
the body (`body_R_cam`, lever arm `body_t_cam` in metres); `LocalFrame` is fixed at the
first pose: origin at the body's start position, heading zero, roll and pitch from the
flight controller's ATTITUDE (or an IMU's gravity) so that local z is down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from vista_edge.errors import ConfigError
from vista_edge.geometry import se3

# Columns are the camera axes (x right, y down, z forward) written in body FRD coordinates.
BODY_R_CAM_FORWARD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# Looking down, top of the image towards the nose: image down is body backwards.
BODY_R_CAM_DOWN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
MOUNTING_NAMES = {"forward": BODY_R_CAM_FORWARD, "down": BODY_R_CAM_DOWN}


def _floats(text: str, count: int, what: str, example: str) -> np.ndarray:
    parts = text.split(",")
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        values = np.array([])
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise ConfigError(f"bad {what} {text!r}: give {count} comma-separated numbers, e.g. {example}")
    return values


@dataclass(frozen=True)
class Mounting:
    """How the camera sits on the vehicle: `body_R_cam` (3, 3) and lever arm `body_t_cam` (3,) metres, FRD."""

    body_R_cam: np.ndarray
    body_t_cam: np.ndarray

    def __post_init__(self) -> None:
        if self.body_R_cam.shape != (3, 3) or self.body_t_cam.shape != (3,):
            raise ValueError("Mounting needs a (3, 3) rotation and a (3,) lever arm")

    @property
    def body_T_cam(self) -> np.ndarray:
        return se3.from_rotation_translation(self.body_R_cam, self.body_t_cam)

    @property
    def cam_T_body(self) -> np.ndarray:
        return se3.inverse(self.body_T_cam)


def parse_mounting(text: str, lever_arm: str = "0,0,0") -> Mounting:
    """`forward`, `down`, or `roll,pitch,yaw` degrees of the camera relative to the forward mount."""
    arm = _floats(lever_arm, 3, "--camera-lever-arm", "0.10,0,0.05 (metres, body FRD)")
    if text in MOUNTING_NAMES:
        return Mounting(MOUNTING_NAMES[text], arm)
    if text.count(",") != 2:
        raise ConfigError(
            f"bad --camera-mount {text!r}: use forward, down, or ROLL,PITCH,YAW in degrees (e.g. 0,-30,0)"
        )
    roll, pitch, yaw = _floats(text, 3, "--camera-mount", "0,-30,0")
    tilt = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_matrix()
    return Mounting(tilt @ BODY_R_CAM_FORWARD, arm)


def level_rotation(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """local_R_body at start: the body's roll and pitch with the heading set to zero (ZYX order)."""
    return Rotation.from_euler("ZYX", [0.0, pitch_rad, roll_rad]).as_matrix()


def roll_pitch_from_accel(accel_body: np.ndarray) -> tuple[float, float]:
    """Roll and pitch of a body at rest from its accelerometer (specific force, FRD: (0, 0, -g) when level)."""
    ax, ay, az = np.asarray(accel_body, dtype=np.float64)
    return float(np.arctan2(-ay, -az)), float(np.arctan2(ax, np.hypot(ay, az)))


@dataclass(frozen=True)
class LocalFrame:
    """Maps SLAM camera poses to the body pose in the levelled local FRD frame.

    Built once from the first pose (`world_T_cam0`, SE(3) in SLAM world units) and the
    start attitude; `metric_scale` (metres per SLAM world unit) is applied at each call so
    that a new scale keeps the origin at the start position.
    """

    mounting: Mounting
    world_T_cam0: np.ndarray
    local_R_body0: np.ndarray

    def local_T_body(self, world_T_cam: np.ndarray, metric_scale: float) -> np.ndarray:
        """SE(3) camera pose in SLAM world units -> SE(3) body pose in the local frame, metres."""
        world_T_body = _scaled(world_T_cam, metric_scale) @ self.mounting.cam_T_body
        return self.local_T_world(metric_scale) @ world_T_body

    def local_T_world(self, metric_scale: float) -> np.ndarray:
        """The local frame's pose of the SLAM world, world points scaled to metres first."""
        world_T_body0 = _scaled(self.world_T_cam0, metric_scale) @ self.mounting.cam_T_body
        return se3.from_rotation_translation(self.local_R_body0, np.zeros(3)) @ se3.inverse(world_T_body0)


def _scaled(world_T_cam: np.ndarray, metric_scale: float) -> np.ndarray:
    T = world_T_cam.copy()
    T[:3, 3] = T[:3, 3] * metric_scale
    return T


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> Hamilton quaternion (w, x, y, z), w >= 0 (MAVLink's order)."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q
