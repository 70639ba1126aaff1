"""Pose-stream error against ground truth, per axis, and the EKF noise parameters it calls for.

ArduPilot takes its external-vision noise from `VISO_POS_M_NSE` / `VISO_VEL_M_NSE` /
`VISO_YAW_M_NSE` (what we send is below those floors), PX4 from the sent variances floored by
`EKF2_EVP_NOISE` / `EKF2_EVV_NOISE` / `EKF2_EVA_NOISE`: both should be the error the stream
really has. Each run replays a rendered flight at 30 Hz through the real live loop
(`runtime.live.app.run_live`, the scenes oracle as the network, optionally at a real export's
cost) and records the UDP JSON stream (position, attitude, body velocity of every tracked
frame). Against the flight's exact ground truth (body = camera, forward mount), after one
Sim(3) fit of the positions (a monocular stream's frame and scale are its own) and one fit of
the attitude offset:
- position error per axis (world x, y horizontal, z vertical): total std, and the short-term
  part (minus its 1 s centred mean: what the EKF's innovations see over its own time constant);
- velocity error per axis (the stream's body velocity rotated into the world and scaled);
- yaw error (heading of the body's forward axis).
Recommended values: the largest per-axis total error over the flights, rounded up (position
to 5 cm, velocity to 5 cm/s, yaw to 0.01 rad) — the EKF must accept the stream's worst honest
error, not its average.

Usage: .venv/bin/python benchmarks/stream_noise.py [--flights dolly,loop2] [--cost free|int8] [--repeats N]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import socket
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
from live import FLIGHTS, flight_sequence
from live_frontends import FREE, FULL_INT8, costed_oracle
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
CAMERA_HZ = 30.0
SHORT_TERM_S = 1.0
PX4_EVA_NOISE_MIN = 0.05  # rad: the smallest EKF2_EVA_NOISE PX4 takes
MIN_STRETCH = 60  # tracked poses (2 s) for a stretch between resets to be fitted
COSTS = {"free": FREE, "int8": FULL_INT8}


class UdpRecorder:
    """Collects the JSON pose datagrams sent to its port."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.records: list[dict] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.records.append(json.loads(self.sock.recv(65535)))
            except TimeoutError:
                continue

    def close(self) -> list[dict]:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()
        return self.records


def stream_of(sequence: Path, cost_name: str, out: Path) -> list[dict]:
    """Run the live loop on the flight and return its tracked UDP JSON samples."""
    from runtime.cli.live_config import live_run_config
    from runtime.cli.run import build_parser
    from runtime.live import app

    recorder = UdpRecorder()
    argv = ["--tum", str(sequence), "--realtime", "--udp-json", f"127.0.0.1:{recorder.port}", "-q", "-o", str(out)]
    try:
        factory = functools.partial(costed_oracle, str(sequence), COSTS[cost_name])
        app.run_live(live_run_config(build_parser().parse_args(argv), frontend_factory=factory))
    finally:
        records = recorder.close()
    return [r for r in records if r["quality"] >= 0]


def truth_of(sequence: Path) -> tuple[np.ndarray, np.ndarray]:
    """(world_T_body (N, 4, 4), world velocity (N, 3)) at the flight's frames; body FRD, forward mount."""
    if str(REPO / "tests") not in sys.path:
        sys.path.insert(0, str(REPO / "tests"))
    from scene_flights import flight_trajectory

    from runtime.stream.frames import BODY_R_CAM_FORWARD

    world_T_cam, duration = flight_trajectory(sequence)
    times = np.arange(round(duration * CAMERA_HZ) + 1) / CAMERA_HZ
    poses = np.stack([world_T_cam(t) for t in times])
    poses[:, :3, :3] = poses[:, :3, :3] @ BODY_R_CAM_FORWARD.T
    h = 1e-3
    velocity = np.stack([(world_T_cam(t + h)[:3, 3] - world_T_cam(t - h)[:3, 3]) / (2 * h) for t in times])
    return poses, velocity


def heading(world_R_body: np.ndarray) -> np.ndarray:
    """Heading (rad) of the body's forward axis in the z-up world."""
    return np.arctan2(world_R_body[..., 1, 0], world_R_body[..., 0, 0])


def segment_errors(records: list[dict], truth: tuple[np.ndarray, np.ndarray]) -> dict[str, np.ndarray]:
    """Position (N, 3), velocity (N, 3) and yaw (N,) errors of one reset-free stretch after its fits."""
    from vista_edge.evaluation import umeyama
    from vista_edge.geometry import so3

    poses, velocity = truth
    index = np.array([r["seq"] for r in records])
    position = np.array([r["position_m"] for r in records])
    local_R_body = Rotation.from_quat(np.array([r["quat_wxyz"] for r in records])[:, [1, 2, 3, 0]]).as_matrix()
    velocity_local = np.einsum("nij,nj->ni", local_R_body, np.array([r["velocity_body_mps"] for r in records]))
    fit = umeyama(position, poses[index, :3, 3], with_scale=True)
    world_R_est = fit.rotation @ local_R_body
    offset = poses[index, :3, :3] @ np.swapaxes(world_R_est, 1, 2)  # each frame's attitude offset
    world_R_est = so3.project(offset.sum(axis=0)) @ world_R_est  # the chordal mean of the offsets
    return {
        "index": index,
        "position": fit.apply(position) - poses[index, :3, 3],
        "velocity": fit.scale * velocity_local @ fit.rotation.T - velocity[index],
        "yaw": np.angle(np.exp(1j * (heading(world_R_est) - heading(poses[index, :3, :3])))),
    }


def errors(records: list[dict], sequence: Path) -> dict[str, np.ndarray] | None:
    """Errors of every tracked pose, each stretch between `reset_counter` changes fitted on its own.

    A reset tells the EKF that the frame moved (it re-anchors there), so one fit across resets
    would count the re-anchoring as error; stretches shorter than `MIN_STRETCH` are left out
    (None when none is that long: a starved run).
    """
    poses, velocity = truth_of(sequence)
    keep = [r for r in records if 0 <= r["seq"] < len(poses)]
    stretches = [
        [r for r in keep if r["reset_counter"] == counter] for counter in sorted({r["reset_counter"] for r in keep})
    ]
    parts = [segment_errors(s, (poses, velocity)) for s in stretches if len(s) >= MIN_STRETCH]
    if not parts:
        return None
    merged = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
    merged["stretches"] = np.array(len(parts))
    return merged


def short_term(error: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The error minus its centred 1 s mean (frames by index; gaps just shorten the window)."""
    half = SHORT_TERM_S * CAMERA_HZ / 2
    means = np.stack([error[np.abs(index - i) <= half].mean(axis=0) for i in index])
    return error - means


def round_up(value: float, step: float) -> float:
    return math.ceil(value / step - 1e-9) * step


def measure(flight: str, cost_name: str, out: Path) -> dict | None:
    """Per-axis error stds of one flight's stream: position (total, short-term), velocity; yaw RMS."""
    sequence = flight_sequence(flight)
    e = errors(stream_of(sequence, cost_name, out), sequence)
    if e is None:
        return None
    return {
        "poses": len(e["index"]),
        "stretches": int(e["stretches"]),
        "position": e["position"].std(axis=0),
        "position_short": short_term(e["position"], e["index"]).std(axis=0),
        "velocity": e["velocity"].std(axis=0),
        "yaw": float(np.sqrt(np.mean(e["yaw"] ** 2))),
    }


def row(flight: str, m: dict | None) -> str:
    if m is None:
        return f"| {flight} | no reset-free stretch of {MIN_STRETCH} tracked poses (a starved run) | - | - | - |"
    position = " / ".join(f"{a:.3f} ({b:.3f})" for a, b in zip(m["position"], m["position_short"], strict=True))
    velocity = " / ".join(f"{a:.3f}" for a in m["velocity"])
    return f"| {flight} | {m['poses']} in {m['stretches']} | {position} | {velocity} | {m['yaw']:.3f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", default="dolly,loop2", help="comma-separated flights (benchmarks/live.py)")
    parser.add_argument("--cost", choices=sorted(COSTS), default="free", help="network cost per call (default free)")
    parser.add_argument("--repeats", type=int, default=1, help="runs per flight (the recommendation takes the worst)")
    args = parser.parse_args()
    unknown = [name for name in args.flights.split(",") if name not in FLIGHTS]
    if unknown:
        parser.error(f"unknown flight {unknown[0]!r}: choose from {', '.join(FLIGHTS)}")
    if args.repeats < 1:
        parser.error(f"--repeats must be 1 or more, got {args.repeats}")
    print(
        "| flight | tracked poses in reset-free stretches | position std x / y / z m (short-term) | "
        "velocity std x / y / z m/s | yaw RMS rad |"
    )
    print("|---|---:|---:|---:|---:|")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for flight in args.flights.split(","):
            for run in range(args.repeats):
                results.append(measure(flight, args.cost, Path(tmp) / f"{flight}-{run}"))
                print(row(flight, results[-1]), flush=True)
    measured = [m for m in results if m is not None]
    if not measured:
        raise SystemExit("stream_noise: no run tracked long enough to measure; rerun on a less loaded machine")
    position = round_up(max(float(m["position"].max()) for m in measured), 0.05)
    velocity = round_up(max(float(m["velocity"].max()) for m in measured), 0.05)
    yaw = round_up(max(m["yaw"] for m in measured), 0.01)
    print(f"ArduPilot: VISO_POS_M_NSE {position:.2f}  VISO_VEL_M_NSE {velocity:.2f}  VISO_YAW_M_NSE {yaw:.2f}")
    px4_yaw = max(yaw, PX4_EVA_NOISE_MIN)
    print(f"PX4:       EKF2_EVP_NOISE {position:.2f}  EKF2_EVV_NOISE {velocity:.2f}  EKF2_EVA_NOISE {px4_yaw:.2f}")


if __name__ == "__main__":
    main()
