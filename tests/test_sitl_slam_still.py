"""A still camera on its pad arms a real ArduCopter, end to end through vista-edge's SLAM.

The `vista-edge` entry point runs as a user runs it: a rendered still camera (fresh sensor
noise every frame, `scene_flights.still_sequence`) replayed at 30 Hz with `--realtime`, the
scenes oracle as the network (`--frontend-factory live_factories:still_oracle`), `--scale 1`,
`--gps-origin`, and `--mavlink udpin:` on the companion port of an ArduCopter 4.7 SITL
configured from docs/flight-controller.md's parameter block. Only ArduCopter's own telemetry is judged:
"origin set", "is using external nav data" a few seconds after the first tracked pose, the
EKF's horizontal position flags, `LOCAL_POSITION_NED` at the pad, arming in GUIDED and LOITER.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO
from live_helpers import free_udp_port
from pymavlink import mavutil
from scene_flights import cycled_tum, still_sequence
from sitl_helpers import companion_parameters, running_sitl

pytestmark = pytest.mark.slow

ORIGIN = "-35.363261,149.165230,584"
FUSED_TEXT = r"EKF3 IMU0 is using external nav data"
RECORDING_S = 120.0  # longer than the test needs: SIGTERM ends the run
START_TIMEOUT_S = 60.0  # keyframe process spawned, oracle loaded, ATTITUDE waited for: generous on a loaded machine
FUSED_AFTER_FIRST_POSE_S = 5.0  # "within a few seconds" of the first tracked pose
EXIT_TIMEOUT_S = 90.0  # SIGTERM -> final PGO and output folder written


def start_vista_edge(tum, out, port: int) -> subprocess.Popen:
    command = [sys.executable, "-m", "runtime.cli", "--tum", str(tum), "--realtime", "--scale", "1"]
    command += ["--mavlink", f"udpin:127.0.0.1:{port}", f"--gps-origin={ORIGIN}"]
    command += ["--frontend-factory", "live_factories:still_oracle", "-q", "-o", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    return subprocess.Popen(command, cwd=out.parent, env=env, stderr=(out.parent / "vista-edge.stderr").open("w"))


def stop(process: subprocess.Popen) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
    try:
        return process.wait(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=10.0)
        raise


def test_a_still_camera_through_slam_is_fused_and_arms(tmp_path):
    tum = cycled_tum(still_sequence(), tmp_path / "tum", RECORDING_S)
    out = tmp_path / "out"
    (tmp_path / "sitl").mkdir()
    port = free_udp_port()
    with running_sitl(tmp_path / "sitl", f"udpclient:127.0.0.1:{port}") as sitl:
        sitl.configure(companion_parameters())
        sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
        sitl.stream(mavutil.mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5)
        started = time.monotonic()
        vista = start_vista_edge(tum, out, port)
        try:
            assert sitl.wait_text(r"EKF3 IMU0 origin set", START_TIMEOUT_S, started), sitl.texts(started)
            assert sitl.wait_text(FUSED_TEXT, START_TIMEOUT_S, started), sitl.texts(started)
            fused_at = time.monotonic()  # wait_text returns as the message arrives
            time.sleep(2.0)
            recent = sitl.of_type("LOCAL_POSITION_NED", time.monotonic() - 1.0)
            assert len(recent) >= 5
            position = np.median([[m.x, m.y, m.z] for m in recent], axis=0)
            flags = sitl.of_type("EKF_STATUS_REPORT")[-1].flags
            assert flags & mavutil.mavlink.EKF_POS_HORIZ_REL and flags & mavutil.mavlink.EKF_POS_HORIZ_ABS, flags
            armed = {}
            for mode in ("GUIDED", "LOITER"):
                sitl.set_mode(mode)
                since = time.monotonic()
                armed[mode] = sitl.arm(timeout_s=30.0)
                assert armed[mode], f"{mode} did not arm: {sitl.texts(since)[-6:]}"
                sitl.disarm()
        finally:
            code = stop(vista)
        texts = sitl.texts(started)
    stderr = (tmp_path / "vista-edge.stderr").read_text()
    assert code == 0, stderr
    assert "Traceback" not in stderr and "no ATTITUDE" not in stderr, stderr

    # The camera never moved: the local frame's origin is the pad, and so is the EKF's position.
    np.testing.assert_allclose(position, 0.0, atol=0.05)
    rows = np.loadtxt(out / "live_poses.csv", delimiter=",", skiprows=1)
    tracked = rows[rows[:, 10] >= 0]
    first_pose_s = tracked[0, 1]  # capture clock: CLOCK_MONOTONIC, ours too
    fused_after_s = fused_at - first_pose_s
    print(f"first tracked pose {first_pose_s - started:.1f} s after start, fused {fused_after_s:.1f} s after it")
    assert fused_after_s < FUSED_AFTER_FIRST_POSE_S, texts
    assert len(tracked) >= 0.9 * len(rows[rows[:, 1] >= first_pose_s]), "the still camera kept losing its pose"
    assert np.abs(tracked[:, 3:6]).max() < 0.05, "a still camera's pose wandered"  # a keyframe's pass is ~1 cm off
    assert not [t for t in texts if "stopped aiding" in t or "EKF variance" in t], texts

    summary = json.loads((out / "live_summary.json").read_text())
    assert summary["levelled_from"] == "attitude" and summary["stopped_by"] == "SIGTERM"
    assert summary["links"]["mavlink"]["count"] >= summary["frames"] * 0.95
