"""The MAVLink messages vista-edge writes, built from a pose sample or an incoming request.

What the flight controllers read of them (checked against ArduPilot 4.7 `GCS_Common.cpp` /
`AP_VisualOdom_MAV.cpp` and PX4 1.15+ `mavlink_receiver.cpp`):
- ODOMETRY: ArduPilot takes it only with `LOCAL_FRD` / `BODY_FRD`; its position noise is
  `cbrt(var_x² + var_y² + var_z²)` clamped to [VISO_POS_M_NSE, 100] m, the angle noise the same
  on the roll/pitch/yaw variances clamped to [VISO_YAW_M_NSE, 1.5] rad, the velocity noise is
  always VISO_VEL_M_NSE; `quality` below VISO_QUAL_MIN (default 0) is dropped. PX4 reads position,
  quaternion, velocity, their covariance diagonals (floored by EKF2_EVP/EVA/EVV_NOISE) and `quality`
  (dropped below EKF2_EV_QMIN when that is 1 or more: its default 0 checks nothing, so a lost
  frame's quality -1 would be fused; `MavlinkOutput` never sends PX4 a lost frame;
  `tests/test_px4_odometry.py`).
- VISION_POSITION_ESTIMATE: both; VISION_SPEED_ESTIMATE: ArduPilot only (PX4 has no handler).
"""

from __future__ import annotations

import struct

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from scipy.spatial.transform import Rotation

from runtime.stream.sample import PoseSample, upper_triangle


def odometry_message(mav: mavlink2.MAVLink, sample: PoseSample) -> mavlink2.MAVLink_message:
    """ODOMETRY #331 in the only frame pair ArduPilot accepts: LOCAL_FRD pose, BODY_FRD velocity."""
    return mav.odometry_encode(
        time_usec=sample.capture_ns // 1000,
        frame_id=mavlink2.MAV_FRAME_LOCAL_FRD,
        child_frame_id=mavlink2.MAV_FRAME_BODY_FRD,
        x=float(sample.position_local[0]),
        y=float(sample.position_local[1]),
        z=float(sample.position_local[2]),
        q=[float(v) for v in sample.quat_wxyz_local_body],
        vx=float(sample.velocity_body[0]),
        vy=float(sample.velocity_body[1]),
        vz=float(sample.velocity_body[2]),
        rollspeed=float(sample.angular_velocity_body[0]),
        pitchspeed=float(sample.angular_velocity_body[1]),
        yawspeed=float(sample.angular_velocity_body[2]),
        pose_covariance=upper_triangle(sample.pose_covariance),
        velocity_covariance=upper_triangle(np.pad(sample.velocity_covariance, ((0, 3), (0, 3)))),
        reset_counter=sample.reset_counter,
        estimator_type=mavlink2.MAV_ESTIMATOR_TYPE_VIO,
        quality=sample.quality,
    )


def vision_messages(mav: mavlink2.MAVLink, sample: PoseSample) -> list[mavlink2.MAVLink_message]:
    """VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE (local frame velocity) for older ArduPilot firmware."""
    quat_xyzw = np.roll(sample.quat_wxyz_local_body, -1)
    local_R_body = Rotation.from_quat(quat_xyzw).as_matrix()
    # Intrinsic ZYX (yaw, pitch, roll) is the aerospace convention MAVLink's euler angles use.
    yaw, pitch, roll = Rotation.from_quat(quat_xyzw).as_euler("ZYX")
    usec = sample.capture_ns // 1000
    velocity_local = local_R_body @ sample.velocity_body
    velocity_cov_local = local_R_body @ sample.velocity_covariance @ local_R_body.T
    position = mav.vision_position_estimate_encode(
        usec,
        *(float(v) for v in sample.position_local),
        float(roll),
        float(pitch),
        float(yaw),
        covariance=upper_triangle(sample.pose_covariance),
        reset_counter=sample.reset_counter,
    )
    speed = mav.vision_speed_estimate_encode(
        usec,
        *(float(v) for v in velocity_local),
        covariance=[float(v) for v in velocity_cov_local.ravel()],
        reset_counter=sample.reset_counter,
    )
    return [position, speed]


class TargetedTimesync(mavlink2.MAVLink_timesync_message):
    """TIMESYNC with the `target_system` / `target_component` extension fields.

    pymavlink's common dialect predates them; a reply without them is a broadcast that
    ArduPilot forwards to every link. Extension fields do not change the CRC extra.
    """

    payload_layout = struct.Struct("<qqBB")

    def __init__(self, tc1: int, ts1: int, target_system: int, target_component: int) -> None:
        super().__init__(tc1, ts1)
        self._fieldnames = ["tc1", "ts1", "target_system", "target_component"]
        self.target_system = target_system
        self.target_component = target_component

    def pack(self, mav: mavlink2.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.payload_layout.pack(self.tc1, self.ts1, self.target_system, self.target_component)
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def timesync_reply(request: mavlink2.MAVLink_message, now_ns: int) -> TargetedTimesync:
    """The answer to a TIMESYNC request: our clock, its stamp mirrored, addressed to the requester."""
    return TargetedTimesync(now_ns, request.ts1, request.get_srcSystem(), request.get_srcComponent())


def message_interval_request(
    mav: mavlink2.MAVLink, target_system: int, message_id: int, rate_hz: float
) -> mavlink2.MAVLink_message:
    """MAV_CMD_SET_MESSAGE_INTERVAL to the autopilot: ArduPilot streams nothing on a companion port unasked."""
    return mav.command_long_encode(
        target_system,
        mavlink2.MAV_COMP_ID_AUTOPILOT1,
        mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
        0,
        float(message_id),
        1e6 / rate_hz,
        0,
        0,
        0,
        0,
        0,
    )
