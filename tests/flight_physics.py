"""A rendered flight as ArduCopter SITL's physics (JSON backend) and as the camera, on one clock.

`TruthTable` samples the flight's continuous camera trajectory (`scene_flights.flight_trajectory`)
at 1 kHz into the vehicle's true state in NED: position, velocity, attitude, and the IMU a body
moving so would measure (body rates; specific force, gravity included). The camera is mounted
forward, looking along the body's x axis (`runtime.stream.frames.BODY_R_CAM_FORWARD`).

`JsonPhysics` answers SITL's servo packets with that state (`JsonBackend`: physics time advances
one SITL frame per packet, and SITL advances only as we answer). Before `flight_start_s` the vehicle
sits still at the flight's first pose (on its pad).

`PhysicsCamera` is the camera of the same flight on the same clock: frame n is captured when
physics time reaches n/30 s after the camera started, and shows the flight's frame
`n - pad frames` (its first frame while on the pad); a loop slower than the camera gets the
newest frame, as from a real driver. Lock-step end to end: what vision sees and what the IMU
feels happen at the same physics instant, however loaded the machine is.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from runtime.sources.base import Frame
from runtime.stream.frames import BODY_R_CAM_FORWARD

GRAVITY = 9.80665
JSON_MAGIC = 18458
TABLE_HZ = 1000.0
CAMERA_HZ = 30.0
RECORDING_T0_NS = 1_700_000_000 * 10**9  # the scenes tool's frame 0 (make_sequences.T0)
NED_R_WORLD = np.diag([1.0, -1.0, -1.0])  # the scenes world is z up: x north, y west
STALL_S = 20.0  # physics time not advancing for this long (wall clock): SITL is gone, the camera ends


@dataclass(frozen=True)
class TruthTable:
    """The vehicle's true state at 1 kHz over the flight: NED metres, m/s, m/s^2, wxyz, rad/s; body FRD IMU."""

    position: np.ndarray  # (N, 3)
    velocity: np.ndarray  # (N, 3)
    quat_wxyz: np.ndarray  # (N, 4) NED_R_body, sign-continuous
    gyro_body: np.ndarray  # (N, 3)
    accel_body: np.ndarray  # (N, 3) specific force
    duration_s: float

    @classmethod
    def from_trajectory(cls, world_T_cam: Callable[[float], np.ndarray], duration_s: float) -> TruthTable:
        times = np.arange(0.0, duration_s + 0.5 / TABLE_HZ, 1.0 / TABLE_HZ)
        poses = np.stack([world_T_cam(t) for t in times])
        position = poses[:, :3, 3] @ NED_R_WORLD.T
        ned_R_body = NED_R_WORLD @ poses[:, :3, :3] @ BODY_R_CAM_FORWARD.T
        velocity = np.gradient(position, 1.0 / TABLE_HZ, axis=0)
        accel_ned = np.gradient(velocity, 1.0 / TABLE_HZ, axis=0)
        rotations = Rotation.from_matrix(ned_R_body)
        steps = (rotations[:-1].inv() * rotations[1:]).as_rotvec() * TABLE_HZ  # body rates between samples
        gyro = np.vstack([steps[:1], 0.5 * (steps[:-1] + steps[1:]), steps[-1:]])
        specific_force = np.einsum("nji,nj->ni", ned_R_body, accel_ned - np.array([0.0, 0.0, GRAVITY]))
        xyzw = rotations.as_quat()
        flips = np.cumprod(np.where(np.sum(xyzw[1:] * xyzw[:-1], axis=1) < 0, -1.0, 1.0))
        xyzw[1:] *= flips[:, None]
        return cls(position, velocity, xyzw[:, [3, 0, 1, 2]], gyro, specific_force, float(duration_s))

    def yaw0(self) -> float:
        """The body's heading at the start (rad): vista-edge's local frame has heading 0 there."""
        w, x, y, z = self.quat_wxyz[0]
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def position_at(self, flight_s: np.ndarray) -> np.ndarray:
        """True NED positions at flight times (s), interpolated in the table."""
        times = np.arange(len(self.position)) / TABLE_HZ
        return np.stack([np.interp(flight_s, times, self.position[:, axis]) for axis in range(3)], axis=-1)

    def in_local_frame(self, position_ned: np.ndarray) -> np.ndarray:
        """NED positions -> vista-edge's local frame (origin at the start, heading zero, levelled)."""
        c, s = math.cos(self.yaw0()), math.sin(self.yaw0())
        local_R_ned = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        return (position_ned - self.position[0]) @ local_R_ned.T

    def state(self, flight_s: float | None) -> dict:
        """The JSON backend's state at flight time `flight_s` (None or < 0: still at the first pose)."""
        if flight_s is None or flight_s < 0 or flight_s > self.duration_s:
            index = 0 if flight_s is None or flight_s < 0 else len(self.position) - 1
            return self._still(index)
        x = flight_s * TABLE_HZ
        i = min(int(x), len(self.position) - 2)
        f = x - i

        def mix(a: np.ndarray) -> list[float]:
            return ((1 - f) * a[i] + f * a[i + 1]).tolist()

        quat = (1 - f) * self.quat_wxyz[i] + f * self.quat_wxyz[i + 1]
        return {
            "imu": {"gyro": mix(self.gyro_body), "accel_body": mix(self.accel_body)},
            "position": mix(self.position),
            "velocity": mix(self.velocity),
            "quaternion": (quat / np.linalg.norm(quat)).tolist(),
        }

    def _still(self, index: int) -> dict:
        quat = self.quat_wxyz[index]
        ned_R_body = Rotation.from_quat(quat[[1, 2, 3, 0]]).as_matrix()
        return {
            "imu": {"gyro": [0.0, 0.0, 0.0], "accel_body": (ned_R_body.T @ [0.0, 0.0, -GRAVITY]).tolist()},
            "position": self.position[index].tolist(),
            "velocity": [0.0, 0.0, 0.0],
            "quaternion": quat.tolist(),
        }


class JsonBackend:
    """Answers SITL's JSON servo packets with `state_at(physics_s)`: physics time advances one SITL
    frame per packet, and SITL advances only as we answer (lock-step)."""

    def __init__(self, port: int, state_at: Callable[[float], dict]) -> None:
        self.state_at = state_at
        self.time_s = 0.0
        self.clock = (time.monotonic_ns(), 0.0)  # (host ns, physics s) at the newest packet
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", port))
        self._sock.settimeout(0.2)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="json-physics", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                packet, sender = self._sock.recvfrom(256)
            except TimeoutError:
                continue
            magic, frame_rate, _ = struct.unpack_from("<HHI", packet)
            if magic != JSON_MAGIC:
                continue
            self.time_s += 1.0 / max(frame_rate, 1)
            self.clock = (time.monotonic_ns(), self.time_s)
            state = {"timestamp": self.time_s, **self.state_at(self.time_s)}
            # ArduPilot's JSON reader wants compact separators and one object per line.
            self._sock.sendto(("\n" + json.dumps(state, separators=(",", ":")) + "\n").encode(), sender)

    def host_ns_at(self, physics_s: float) -> int:
        """The host monotonic time of a physics instant (from the newest packet's pair)."""
        host_ns, at_s = self.clock
        return host_ns + round((physics_s - at_s) * 1e9)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()


class JsonPhysics(JsonBackend):
    """SITL's JSON physics from a `TruthTable` (see the module docstring); `time_s` is physics time."""

    def __init__(self, port: int, truth: TruthTable) -> None:
        self.truth = truth
        self.flight_start_s: float | None = None
        super().__init__(port, self._state)

    def _state(self, time_s: float) -> dict:
        start = self.flight_start_s
        return self.truth.state(None if start is None else time_s - start)


class PhysicsCamera:
    """The flight's frames on physics time (see the module docstring); a `FrameSource` for the live loop."""

    def __init__(self, physics: JsonPhysics, sequence: Path, pad_s: float) -> None:
        self.physics = physics
        self.name = f"{sequence.name} (on SITL physics time)"
        listing = [line.split()[1] for line in (sequence / "rgb.txt").read_text().splitlines() if line[0] != "#"]
        self._paths = [sequence / name for name in listing]
        self.pad_frames = round(pad_s * CAMERA_HZ)
        self.start_s: float | None = None  # physics time of the camera's first frame
        self.dropped = 0
        self._stop = threading.Event()

    def __iter__(self) -> Iterator[Frame]:
        physics = self.physics
        self.start_s = physics.time_s
        physics.flight_start_s = self.start_s + self.pad_frames / CAMERA_HZ
        pad_image = _read_rgb(self._paths[0])
        last = -1
        stalled_since = time.monotonic()
        seen_s = physics.time_s
        while not self._stop.is_set():
            now_s = physics.time_s
            if now_s != seen_s:
                seen_s, stalled_since = now_s, time.monotonic()
            elif time.monotonic() - stalled_since > STALL_S:
                return
            n = math.floor((now_s - self.start_s) * CAMERA_HZ + 1e-9)
            if n <= last:
                time.sleep(0.002)
                continue
            index = n - self.pad_frames
            if index >= len(self._paths):
                return
            self.dropped += max(0, n - last - 1)
            last = n
            captured_s = self.start_s + n / CAMERA_HZ
            yield Frame(
                rgb=pad_image if index <= 0 else _read_rgb(self._paths[index]),
                timestamp_ns=physics.host_ns_at(captured_s),
                seq=n,
                source_ns=RECORDING_T0_NS + round(index * 1e9 / CAMERA_HZ),
            )

    def flight_index(self, seq: int) -> int:
        """The flight frame shown at camera frame `seq` (0 while on the pad)."""
        return max(0, seq - self.pad_frames)

    def expected_frames(self) -> int | None:
        return None

    def close(self) -> None:
        self._stop.set()


def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr[..., ::-1])
