"""A rendered flight in lock-step with ArduCopter SITL, vision from vista-edge's SLAM on that flight's frames.

The vehicle's true motion is the rendered dolly flight's ground truth (`flight_physics`:
ArduPilot's JSON physics backend, IMU computed from the trajectory). The camera is that
flight's rendered frames on the same physics clock (`PhysicsCamera`, the only thing replaced
in `runtime.live.app.run_live`), after 6 s still on the pad: each frame is captured at the
physics instant it shows, whatever the load; vista-edge's own processing then takes real time,
as on a vehicle. vista-edge runs its real live loop on them (spawned keyframe process, the
scenes oracle as the network with metric passes and `--scale 1`, as a camera with a known
scale; estimating the scale is tested in `test_live_scale.py`) and streams ODOMETRY to SITL's
companion port, configured from docs/flight-controller.md (VISO_DELAY_MS from the latency measured here).
Judged through ArduCopter's telemetry, SITL's clock being physics time: EKF3 fuses external
nav for the whole flight with its innovation test ratios below the gates, LOCAL_POSITION_NED
follows the stream and, after one SE(3) fit of vista-edge's local frame onto the true one
(the frame is fixed at the pad up to SLAM's heading and drift; unfitted errors are printed),
the true path.
"""

from __future__ import annotations

import functools
import json
import sys

import numpy as np
import pytest
from conftest import REPO
from flight_physics import RECORDING_T0_NS, JsonPhysics, PhysicsCamera, TruthTable
from live_helpers import free_udp_port
from oracle_frontend import OracleAdapter, OracleNoise
from pymavlink import mavutil
from scene_flights import flight_trajectory
from sitl_helpers import JSON_PORT_BASE, companion_parameters, free_instance, running_sitl

from runtime.cli.live_config import live_run_config
from runtime.cli.run import build_parser
from runtime.live import app
from vista_edge.evaluation import umeyama

pytestmark = pytest.mark.slow

PAD_S = 6.0  # still on the pad first: the first pose, the EKF's origin and alignment
# Bounds with room for a loaded machine: measured at load 6-7 (4 runs), EKF - stream RMS 0.05-0.08 / max
# 0.12-0.25 m, EKF - truth after the SE(3) fit RMS 0.08-0.13 / max 0.16-0.24 m, innovation ratios <= 0.55.
FOLLOW_RMS_M, FOLLOW_BOUND_M = 0.12, 0.35  # LOCAL_POSITION_NED against the stream at the same instant
TRUTH_RMS_M, TRUTH_BOUND_M = 0.20, 0.50  # LOCAL_POSITION_NED against the true path after an SE(3) fit
INNOVATION_BOUND = 1.0  # EKF_STATUS_REPORT's test ratios: 1 is the gate
VISO_DELAY_MS = 50  # the median capture-to-send latency vista-edge prints on this loaded 2-core machine
METRIC_PASSES = OracleNoise(scale_sigma=0.0)  # every other error of the oracle's default noise stays


def dolly_sequence():
    """The rendered dolly flight of the live benchmark (rendered into the scenes cache on first use)."""
    if str(REPO / "benchmarks") not in sys.path:
        sys.path.insert(0, str(REPO / "benchmarks"))
    from live import flight_sequence

    return flight_sequence("dolly")


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def streamed_at(out, flight_s: np.ndarray) -> np.ndarray:
    """vista-edge's tracked local positions (live_poses.csv) at flight times (s), interpolated."""
    rows = np.loadtxt(out / "live_poses.csv", delimiter=",", skiprows=1)
    rows = rows[rows[:, 10] >= 0]
    stamp_s = rows[:, 2] - RECORDING_T0_NS * 1e-9  # the recording clock: the flight frame's own time
    return np.stack([np.interp(flight_s, stamp_s, rows[:, 3 + axis]) for axis in range(3)], axis=-1)


def flight_parameters() -> dict[str, float]:
    """The documented block on SITL's companion port, VISO_DELAY_MS from the latency this loop shows here."""
    return {**companion_parameters(), "VISO_DELAY_MS": VISO_DELAY_MS}


def test_a_slam_flight_in_lock_step_stays_fused_and_follows_the_truth(tmp_path, monkeypatch):
    sequence = dolly_sequence()
    truth = TruthTable.from_trajectory(*flight_trajectory(sequence))
    instance = free_instance()
    physics = JsonPhysics(JSON_PORT_BASE + 10 * instance, truth)
    camera = PhysicsCamera(physics, sequence, PAD_S)
    monkeypatch.setattr(app, "open_live_source", lambda config: camera)
    port = free_udp_port()
    out = tmp_path / "out"
    argv = ["--tum", str(sequence), "--realtime", "--scale", "1", "--mavlink", f"udpin:127.0.0.1:{port}"]
    argv += ["--gps-origin=-35.36,149.16,584", "-q", "-o", str(out)]
    (tmp_path / "sitl").mkdir()
    try:
        with running_sitl(
            tmp_path / "sitl", f"udpclient:127.0.0.1:{port}", model="JSON:127.0.0.1", instance=instance
        ) as sitl:
            sitl.configure(flight_parameters())
            sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
            sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5)
            config = live_run_config(
                build_parser().parse_args(argv),
                frontend_factory=functools.partial(OracleAdapter, sequence, noise=METRIC_PASSES),
            )
            code = app.run_live(config).exit_code
            end_s = physics.time_s
            messages = list(sitl.messages)
    finally:
        physics.close()
    assert code == 0
    flight_start = physics.flight_start_s
    assert flight_start is not None and end_s >= flight_start + truth.duration_s, "the flight did not finish"
    texts = [m.text for _, m in messages if m.get_type() == "STATUSTEXT"]
    assert "EKF3 IMU0 is using external nav data" in texts
    assert not [t for t in texts if "stopped aiding" in t or "variance" in t or "lane switch" in t], texts

    # SITL's clock is physics time (the JSON backend's timestamps): LOCAL_POSITION_NED against the truth then.
    flight = [
        (host, m)
        for host, m in messages
        if m.get_type() == "LOCAL_POSITION_NED" and 0 <= m.time_boot_ms * 1e-3 - flight_start <= truth.duration_s
    ]
    assert len(flight) >= 0.8 * 10 * truth.duration_s, f"{len(flight)} LOCAL_POSITION_NED in the flight"
    flight_s = np.array([m.time_boot_ms * 1e-3 - flight_start for _, m in flight])
    ekf = np.array([[m.x, m.y, m.z] for _, m in flight])
    true_local = truth.in_local_frame(truth.position_at(flight_s))
    path_m = float(np.sum(np.linalg.norm(np.diff(true_local, axis=0), axis=1)))
    unaligned = np.linalg.norm(ekf - true_local, axis=1)
    fit = umeyama(ekf, true_local, with_scale=False)
    aligned = np.linalg.norm(fit.apply(ekf) - true_local, axis=1)
    followed = np.linalg.norm(ekf - streamed_at(out, flight_s), axis=1)
    print(
        f"LOCAL_POSITION_NED over {path_m:.1f} m: - stream RMS {rms(followed):.3f} / max {followed.max():.3f} m; "
        f"- truth (SE(3) fit) RMS {rms(aligned):.3f} / max {aligned.max():.3f} m; - truth in the local frame "
        f"as built RMS {rms(unaligned):.3f} / max {unaligned.max():.3f} m"
    )
    assert rms(followed) < FOLLOW_RMS_M and followed.max() < FOLLOW_BOUND_M
    assert rms(aligned) < TRUTH_RMS_M and aligned.max() < TRUTH_BOUND_M

    # The whole flight fused: every EKF report in it has vision's position and velocity, inside the gates.
    reports = [
        m for host, m in messages if flight[0][0] <= host <= flight[-1][0] and m.get_type() == "EKF_STATUS_REPORT"
    ]
    assert len(reports) >= 0.8 * 5 * truth.duration_s
    needed = mavutil.mavlink.EKF_POS_HORIZ_ABS | mavutil.mavlink.EKF_POS_HORIZ_REL | mavutil.mavlink.EKF_VELOCITY_HORIZ
    assert all(m.flags & needed == needed for m in reports), sorted({m.flags for m in reports})
    ratios = {
        name: max(getattr(m, name) for m in reports)
        for name in ("velocity_variance", "pos_horiz_variance", "pos_vert_variance", "compass_variance")
    }
    print("innovation test ratios (max over the flight):", ratios)
    assert max(ratios.values()) < INNOVATION_BOUND, ratios

    summary = json.loads((out / "live_summary.json").read_text())
    print({k: summary[k] for k in ("frames", "tracked", "lost", "keyframes", "resets", "resets_by_reason")})
    # every tracked frame reached the flight controller; the untracked ones are the start-up's (the
    # first keyframe's latency: no pose in unknown units is ever sent) and are not sent as vision
    assert (
        summary["tracked"] >= 0.9 * summary["frames"] and summary["links"]["mavlink"]["count"] >= summary["tracked"] - 2
    )
