"""MAVLink 2 pose output that ArduPilot and PX4 accept for external vision.

One sender thread writes ODOMETRY (or VISION_POSITION/SPEED_ESTIMATE for older
ArduPilot firmware), a 1 Hz HEARTBEAT as an onboard controller with the visual-inertial
odometry component id, SET_GPS_GLOBAL_ORIGIN until the origin is echoed, and
MAV_CMD_SET_MESSAGE_INTERVAL for ATTITUDE and DISTANCE_SENSOR until they arrive (ArduPilot
streams nothing on a companion port unasked). One receiver thread takes the heartbeat of the
autopilot component (1) as the flight controller's, answers TIMESYNC to its sender (PX4 maps
our timestamps onto its clock with it) and keeps the latest ATTITUDE (levelling the start
frame) and downward DISTANCE_SENSOR (metric scale). `submit` only queues the sample (at most
PENDING_MAX wait, the oldest is dropped first), so the frame loop never waits on the link.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import common as mavlink2

from runtime.outputs.latency import LatencyRecorder
from runtime.outputs.link import Endpoint, ReopeningLink
from runtime.outputs.mavlink_messages import (
    message_interval_request,
    odometry_message,
    timesync_reply,
    vision_messages,
)
from runtime.stream.sample import PoseSample

log = logging.getLogger(__name__)

COMPONENT_VIO = mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197
MESSAGE_SETS = ("odometry", "vision")
MAX_RATE_HZ = 50.0
HEARTBEAT_PERIOD_S = 1.0
# A sample this much closer than 1/rate to the previous one is dropped (frame jitter tolerance).
RATE_SLACK_S = 0.002
# Samples waiting for a late sender thread: each still helps the EKF (it has its capture time).
PENDING_MAX = 4
# Messages asked of the flight controller, at these rates (Hz).
REQUESTED_RATES_HZ = {mavlink2.MAVLINK_MSG_ID_ATTITUDE: 10.0, mavlink2.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0}
# A requested message not seen for this long is asked for again (once per heartbeat period) ...
REQUEST_STALE_NS = 3_000_000_000
# ... at most this many times in a row: a flight controller without a rangefinder never sends one.
REQUEST_TRIES = 5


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
    autopilot: int | None = None  # MAV_AUTOPILOT_* of its heartbeat (ArduPilot 3, PX4 12)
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
    skipped_lost: int = 0  # lost poses not sent (the vision messages cannot mark them lost)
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


def is_flight_controller(heartbeat: mavlink2.MAVLink_message) -> bool:
    """The autopilot component (1) of a vehicle: not a GCS, with a real autopilot type."""
    return (
        heartbeat.get_srcComponent() == mavlink2.MAV_COMP_ID_AUTOPILOT1
        and heartbeat.type != mavlink2.MAV_TYPE_GCS
        and heartbeat.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
    )


class MavlinkOutput:
    """Streams pose samples to a flight controller; see the module docstring.

    `clock` (monotonic seconds) schedules the heartbeat; tests pass a simulated one."""

    label = "mavlink"

    def __init__(
        self, config: MavlinkConfig, link: ReopeningLink | None = None, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self._clock = clock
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
        self._seen_ns: dict[int, int] = {}  # requested message id -> last arrival
        self._request_tries = dict.fromkeys(REQUESTED_RATES_HZ, 0)
        self._px4_warned = False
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

    def _pose_messages(self, sample: PoseSample) -> list[mavlink2.MAVLink_message]:
        """ODOMETRY, or the vision pair; PX4 gets ODOMETRY either way (it reads no VISION_SPEED_ESTIMATE).

        A lost pose goes only to ArduPilot's ODOMETRY, which drops quality -1 by default
        (VISO_QUAL_MIN 0); PX4's default EKF2_EV_QMIN 0 checks no quality and would fuse it.
        """
        px4 = self._state.autopilot == mavlink2.MAV_AUTOPILOT_PX4
        if sample.lost and (px4 or self.config.messages == "vision"):
            return []  # the vision pair has no quality field: a lost pose would be fused as a good one
        if self.config.messages == "odometry" or px4:
            if self.config.messages == "vision" and not self._px4_warned:
                self._px4_warned = True
                log.warning(
                    "mavlink: PX4 has no VISION_SPEED_ESTIMATE handler and takes velocity "
                    "only from ODOMETRY: sending ODOMETRY (use --mavlink-messages odometry with PX4)"
                )
            return [odometry_message(self._mav, sample)]
        return vision_messages(self._mav, sample)

    def _send_pose(self, sample: PoseSample) -> None:
        messages = self._pose_messages(sample)
        if not messages:
            self.counts.skipped_lost += 1
            return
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
        if state.target_system is not None:
            self._request_missing(state.target_system)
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

    def _request_missing(self, target_system: int) -> None:
        """Ask for each requested message not seen lately, REQUEST_TRIES times in a row at most."""
        now = time.monotonic_ns()
        for message_id, rate_hz in REQUESTED_RATES_HZ.items():
            seen = self._seen_ns.get(message_id)
            if seen is not None and now - seen < REQUEST_STALE_NS:
                self._request_tries[message_id] = 0
            elif self._request_tries[message_id] < REQUEST_TRIES:
                self._request_tries[message_id] += 1
                self._send(message_interval_request(self._mav, target_system, message_id, rate_hz))

    def _send_loop(self) -> None:
        next_heartbeat = self._clock()
        while True:
            with self._wake:
                timeout = min(max(0.0, next_heartbeat - self._clock()), HEARTBEAT_PERIOD_S)
                if not self._pending and not self._stop.is_set():
                    self._wake.wait(timeout)
                samples = list(self._pending)
                self._pending.clear()
                stopping = self._stop.is_set()
            for sample in samples:
                self._send_pose(sample)
            if self._clock() >= next_heartbeat:
                self._send_periodic()
                next_heartbeat = self._clock() + HEARTBEAT_PERIOD_S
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
        now = time.monotonic_ns()
        if message.get_msgId() in REQUESTED_RATES_HZ:
            self._seen_ns[message.get_msgId()] = now
        handler = {
            "HEARTBEAT": self._on_heartbeat,
            "ATTITUDE": self._on_attitude,
            "GPS_GLOBAL_ORIGIN": self._on_gps_global_origin,
            "DISTANCE_SENSOR": self._on_distance_sensor,
            "TIMESYNC": self._on_timesync,
        }.get(message.get_type())
        if handler is not None:
            handler(message, now)

    def _on_heartbeat(self, message: mavlink2.MAVLink_message, now: int) -> None:
        if not is_flight_controller(message):
            return  # ground stations, cameras, gimbals and other companions are not the flight controller
        system = message.get_srcSystem()
        if self.config.source_system is None:
            self._mav.srcSystem = system
        self._state = replace(self._state, target_system=system, autopilot=message.autopilot, heartbeat_ns=now)

    def _on_attitude(self, message: mavlink2.MAVLink_message, now: int) -> None:
        self._state = replace(self._state, attitude=Attitude(message.roll, message.pitch, message.yaw, now))

    def _on_gps_global_origin(self, _message: mavlink2.MAVLink_message, _now: int) -> None:
        self._state = replace(self._state, origin_echoed=True)

    def _on_distance_sensor(self, message: mavlink2.MAVLink_message, now: int) -> None:
        if message.orientation != mavlink2.MAV_SENSOR_ROTATION_PITCH_270 or message.current_distance <= 0:
            return
        if message.min_distance <= message.current_distance <= message.max_distance:
            self._state = replace(self._state, range_down_m=message.current_distance / 100.0, range_ns=now)

    def _on_timesync(self, message: mavlink2.MAVLink_message, _now: int) -> None:
        if message.tc1 == 0:  # PX4 asks; we answer with our clock (the one time_usec uses) and its own stamp
            self._send(timesync_reply(message, time.monotonic_ns()))
            self._state = replace(self._state, timesync_answered=self._state.timesync_answered + 1)
