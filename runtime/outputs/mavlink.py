"""MAVLink 2 pose output that ArduPilot and PX4 accept for external vision.

One sender thread writes ODOMETRY (or VISION_POSITION/SPEED_ESTIMATE for older
firmware), a 1 Hz HEARTBEAT as an onboard controller with the visual-inertial odometry
component id, and SET_GPS_GLOBAL_ORIGIN until the origin is echoed. One receiver thread
learns the flight controller's system id from its heartbeat, answers TIMESYNC (PX4 maps
our timestamps onto its clock with it) and keeps the latest ATTITUDE (levelling the
start frame) and downward DISTANCE_SENSOR (metric scale). `submit` only queues the sample
(at most PENDING_MAX wait, the oldest is dropped first), so the frame loop never waits on the link.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from scipy.spatial.transform import Rotation

from runtime.outputs.latency import LatencyRecorder
from runtime.outputs.link import Endpoint, ReopeningLink
from runtime.outputs.sample import PoseSample, upper_triangle

COMPONENT_VIO = mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197
MESSAGE_SETS = ("odometry", "vision")
MAX_RATE_HZ = 50.0
HEARTBEAT_PERIOD_S = 1.0
# A sample this much closer than 1/rate to the previous one is dropped (frame jitter tolerance).
RATE_SLACK_S = 0.002
# Samples waiting for a late sender thread: each still helps the EKF (it has its capture time).
PENDING_MAX = 4


@dataclass(frozen=True)
class GpsOrigin:
    """The EKF origin to set when the vehicle has no GPS: degrees and metres above mean sea level."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


@dataclass(frozen=True)
class MavlinkConfig:
    endpoint: Endpoint
    messages: str = "odometry"
    source_system: int | None = None  # None: take the flight controller's id (start with 1)
    max_rate_hz: float = MAX_RATE_HZ
    gps_origin: GpsOrigin | None = None

    def __post_init__(self) -> None:
        if self.messages not in MESSAGE_SETS:
            raise ValueError(f"messages must be one of {MESSAGE_SETS}, got {self.messages!r}")


@dataclass(frozen=True)
class Attitude:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    received_ns: int


@dataclass(frozen=True)
class FlightControllerState:
    """What the receiver learnt from the flight controller so far."""

    target_system: int | None = None
    heartbeat_ns: int | None = None
    attitude: Attitude | None = None
    origin_echoed: bool = False
    range_down_m: float | None = None
    range_ns: int | None = None
    timesync_answered: int = 0


@dataclass
class SendCounts:
    by_message: dict[str, int] = field(default_factory=dict)
    dropped_rate: int = 0
    replaced: int = 0  # dropped because PENDING_MAX newer samples were waiting for the sender
    link_down: int = 0

    def add(self, name: str) -> None:
        self.by_message[name] = self.by_message.get(name, 0) + 1


class _LinkFile:
    """The file object pymavlink's MAVLink.send writes to; remembers whether the write went out."""

    def __init__(self, link: ReopeningLink) -> None:
        self._link = link
        self.last_ok = False

    def write(self, data: bytes) -> None:
        self.last_ok = self._link.write(data)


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
    """VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE (local frame velocity) for older firmware."""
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


class MavlinkOutput:
    """Streams pose samples to a flight controller; see the module docstring."""

    def __init__(self, config: MavlinkConfig, link: ReopeningLink | None = None) -> None:
        self.config = config
        self.link = link if link is not None else ReopeningLink(config.endpoint, label="mavlink")
        self._file = _LinkFile(self.link)
        self._mav = mavlink2.MAVLink(self._file, srcSystem=config.source_system or 1, srcComponent=COMPONENT_VIO)
        self._parser = mavlink2.MAVLink(None, srcSystem=config.source_system or 1, srcComponent=COMPONENT_VIO)
        self._parser.robust_parsing = True
        self.latency = LatencyRecorder()
        self.counts = SendCounts()
        self._state = FlightControllerState()
        self._send_lock = threading.Lock()
        self._wake = threading.Condition()
        self._pending: deque[PoseSample] = deque()
        self._last_accepted_ns: int | None = None
        self._stop = threading.Event()
        self._sender = threading.Thread(target=self._send_loop, name="mavlink-send", daemon=True)
        self._receiver = threading.Thread(target=self._receive_loop, name="mavlink-recv", daemon=True)
        self._sender.start()
        self._receiver.start()

    # -- frame loop side -------------------------------------------------------------
    def submit(self, sample: PoseSample) -> None:
        """Queue the newest sample; one closer than 1/max_rate to the last accepted is dropped."""
        min_gap_ns = int((1.0 / self.config.max_rate_hz - RATE_SLACK_S) * 1e9)
        with self._wake:
            if self._last_accepted_ns is not None and sample.capture_ns - self._last_accepted_ns < min_gap_ns:
                self.counts.dropped_rate += 1
                return
            self._last_accepted_ns = sample.capture_ns
            if len(self._pending) == PENDING_MAX:
                self._pending.popleft()
                self.counts.replaced += 1
            self._pending.append(sample)
            self._wake.notify()

    @property
    def state(self) -> FlightControllerState:
        return self._state

    def close(self) -> None:
        """Send what is pending, stop both threads and close the link."""
        self._stop.set()
        with self._wake:
            self._wake.notify()
        self._sender.join(timeout=2.0)
        self._receiver.join(timeout=2.0)
        self.link.close()

    # -- sender thread ----------------------------------------------------------------
    def _send(self, message: mavlink2.MAVLink_message) -> bool:
        with self._send_lock:
            self._mav.send(message)
            ok = self._file.last_ok
        if ok:
            self.counts.add(message.get_type())
        else:
            self.counts.link_down += 1
        return ok

    def _send_pose(self, sample: PoseSample) -> None:
        if self.config.messages == "odometry":
            messages = [odometry_message(self._mav, sample)]
        else:
            messages = vision_messages(self._mav, sample)
        sent = [self._send(m) for m in messages]
        if all(sent):
            self.latency.record(sample.capture_ns, time.monotonic_ns())

    def _send_periodic(self) -> None:
        self._send(
            self._mav.heartbeat_encode(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )
        origin, state = self.config.gps_origin, self._state
        if origin is not None and not state.origin_echoed and state.target_system is not None:
            self._send(
                self._mav.set_gps_global_origin_encode(
                    state.target_system,
                    round(origin.latitude_deg * 1e7),
                    round(origin.longitude_deg * 1e7),
                    round(origin.altitude_m * 1000),
                    time.monotonic_ns() // 1000,
                )
            )

    def _send_loop(self) -> None:
        next_heartbeat = time.monotonic()
        while True:
            with self._wake:
                timeout = max(0.0, next_heartbeat - time.monotonic())
                if not self._pending and not self._stop.is_set():
                    self._wake.wait(timeout)
                samples = list(self._pending)
                self._pending.clear()
                stopping = self._stop.is_set()
            for sample in samples:
                self._send_pose(sample)
            if time.monotonic() >= next_heartbeat:
                self._send_periodic()
                next_heartbeat = time.monotonic() + HEARTBEAT_PERIOD_S
            if stopping:
                return

    # -- receiver thread --------------------------------------------------------------
    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            data = self.link.read(0.1)
            if not data:
                continue
            try:
                messages = self._parser.parse_buffer(data) or []
            except mavlink2.MAVError:
                continue
            for message in messages:
                self._handle(message)

    def _handle(self, message: mavlink2.MAVLink_message) -> None:
        kind = message.get_type()
        now = time.monotonic_ns()
        if kind == "HEARTBEAT":
            if message.autopilot == mavlink2.MAV_AUTOPILOT_INVALID or message.type == mavlink2.MAV_TYPE_GCS:
                return  # ground stations and other companions are not the flight controller
            system = message.get_srcSystem()
            if self.config.source_system is None:
                self._mav.srcSystem = system
            self._state = replace(self._state, target_system=system, heartbeat_ns=now)
        elif kind == "ATTITUDE":
            attitude = Attitude(message.roll, message.pitch, message.yaw, now)
            self._state = replace(self._state, attitude=attitude)
        elif kind == "GPS_GLOBAL_ORIGIN":
            self._state = replace(self._state, origin_echoed=True)
        elif kind == "DISTANCE_SENSOR":
            if message.orientation == mavlink2.MAV_SENSOR_ROTATION_PITCH_270 and message.current_distance > 0:
                in_range = message.min_distance <= message.current_distance <= message.max_distance
                if in_range:
                    self._state = replace(self._state, range_down_m=message.current_distance / 100.0, range_ns=now)
        elif kind == "TIMESYNC" and message.tc1 == 0:
            # PX4 asks; we answer with our clock (the one time_usec uses) and its own stamp.
            self._send(self._mav.timesync_encode(time.monotonic_ns(), message.ts1))
            self._state = replace(self._state, timesync_answered=self._state.timesync_answered + 1)
