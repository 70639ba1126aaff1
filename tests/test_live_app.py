"""End to end: realtime-paced recordings through the live loop to MAVLink and UDP JSON."""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import REPO, TINY_MODEL
from live_helpers import MavReader, free_udp_port, socket_reader
from oracle_frontend import OracleAdapter, render_sequence

from runtime.cli.live_config import live_run_config
from runtime.cli.run import build_parser
from runtime.keyframes.backend import SlamBackend
from runtime.keyframes.job import STREAM_PGO_EVERY, live_config
from runtime.live import app
from runtime.live.loop import LiveLoop
from runtime.sources.recorded import open_tum
from runtime.stream.frames import parse_mounting
from runtime.stream.pose_log import PoseLog
from runtime.stream.scale import MetricScale
from vista_edge.evaluation import umeyama
from vista_edge.slam import SchedulingPolicy, Slam

pytestmark = pytest.mark.slow


class Listener:
    """Collects MAVLink from a UDP port in a thread until stopped."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.reader: MavReader = socket_reader(self.sock)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.reader.pump(0.05)

    def wait_for(self, name: str, count: int, timeout_s: float, alive=lambda: True) -> None:
        """Until `count` messages `name` arrived (model loading, a loaded machine: no fixed sleeps)."""
        deadline = time.monotonic() + timeout_s
        while len(self.reader.of_type(name)) < count and time.monotonic() < deadline and alive():
            time.sleep(0.05)

    def close(self) -> MavReader:
        """Stop once the link has been quiet for half a second: everything sent has arrived."""
        seen = -1
        while seen != len(self.reader.messages):
            seen = len(self.reader.messages)
            time.sleep(0.5)
        self._stop.set()
        self._thread.join()
        self.sock.close()
        return self.reader


def sim3_ate(estimate: np.ndarray, truth: np.ndarray) -> float:
    """RMS position error after the best similarity alignment (Umeyama)."""
    aligned = umeyama(estimate, truth, with_scale=True).apply(estimate)
    return float(np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))))


def test_oracle_run_streams_a_tracked_pose_for_every_frame(tmp_path):
    folder = render_sequence("loop2")
    oracle = OracleAdapter(folder)
    listener = Listener()
    # a quarter speed: 2 s of the flight at 7.5 Hz, which a loaded machine still keeps up with (no drops)
    argv = ["--tum", str(folder), "--realtime", "--realtime-speed", "0.25", "--duration", "8", "-o", str(tmp_path)]
    argv += ["--mavlink", f"udpout:127.0.0.1:{listener.port}", "--allow-unscaled", "--level-wait", "0", "-q"]
    config = live_run_config(build_parser().parse_args(argv), frontend_factory=functools.partial(OracleAdapter, folder))
    assert app.run_live(config).exit_code == 0
    reader = listener.close()
    summary = json.loads((tmp_path / "live_summary.json").read_text())
    odometry = reader.of_type("ODOMETRY")
    assert summary["tracked"] + summary["lost"] == summary["frames"] >= 40  # one pose per frame, none held back
    assert len(odometry) == summary["links"]["mavlink"]["count"] >= 0.95 * summary["frames"]
    assert np.all(np.diff([m.time_usec for m in odometry]) > 0)
    tracked = [m for m in odometry if m.quality > 0]
    assert len(tracked) >= 0.5 * len(odometry), f"only {len(tracked)} of {len(odometry)} frames tracked"
    assert len(np.loadtxt(tmp_path / "live_poses.tum")) == summary["tracked"]  # tracked poses only
    assert len(np.loadtxt(tmp_path / "live_poses.csv", delimiter=",", skiprows=1)) == summary["frames"]
    assert (tmp_path / "trajectory.npy").is_file() and (tmp_path / "summary.json").is_file()
    assert summary["keyframe_switches"] >= 3
    # no loop in 2 s of flight: keyframe switches (but the first, which starts the stream) are blended,
    # only a relocalisation may reset
    assert summary["blended_corrections"] >= summary["keyframe_switches"] - 1 - summary["resets"]
    assert summary["resets"] == summary["resets_by_reason"].get("relocalisation", 0) <= 1
    assert {m.reset_counter for m in odometry} == set(range(summary["resets"] + 1))
    ate_m, path_m = tracked_ate(tmp_path, oracle)
    assert ate_m < 0.1 * path_m


def tracked_ate(folder, oracle: OracleAdapter) -> tuple[float, float]:
    """(ATE of the tracked streamed poses, length of the true path over them), metres."""
    rows = np.loadtxt(folder / "live_poses.csv", delimiter=",", skiprows=1)
    good = rows[rows[:, 10] > 0]
    truth = np.array([oracle.sequence.pose(int(seq))[:3, 3] for seq in good[:, 0]])
    return sim3_ate(good[:, 3:6], truth), float(np.sum(np.linalg.norm(np.diff(truth, axis=0), axis=1)))


class LockstepKeyframes:
    """The keyframe process's work done in the frame loop's thread, each frame's before the next: what the
    stream does on a recording then depends on the recording only, never on how busy the machine is.

    Like a keyframe process that is busy for two frames with each one it takes, it is offered every
    `every`-th frame (and every urgent one)."""

    def __init__(self, backend: SlamBackend, every: int = 3) -> None:
        self.backend = backend
        self.snapshots: list = []
        self.every, self.offered = every, 0

    def offer(self, frame, *, urgent: bool = False) -> None:
        self.offered += 1
        if (urgent or self.offered % self.every == 0) and self.backend.wants_frame(urgent):
            self.snapshots.append(self.backend.take_frame(frame, chosen_ns=frame.timestamp_ns))
        while self.backend.backlog:
            self.snapshots.append(self.backend.run_deferred())

    def poll(self) -> list:
        snapshots, self.snapshots = [s for s in self.snapshots if s is not None], []
        return snapshots


def test_whole_oracle_flight_with_its_loop_closure_resets_a_few_times_at_most(tmp_path):
    """Both laps (600 frames, ~180 keyframe switches, a loop closure) in lock step with the keyframe work."""
    folder = render_sequence("loop2")
    oracle = OracleAdapter(folder)
    slam = Slam(OracleAdapter(folder), live_config(None), SchedulingPolicy.live(stream_pgo_every=STREAM_PGO_EVERY))
    pose_log = PoseLog(tmp_path)
    loop = LiveLoop(
        LockstepKeyframes(SlamBackend(slam)), [], parse_mounting("forward"), MetricScale(fixed=1.0), pose_log=pose_log
    )
    for frame in open_tum(folder):
        loop.step(frame)
    pose_log.close()
    stream = loop.stream
    assert loop.stats.frames == 600 and loop.stats.keyframe_switches >= 100 and loop.stats.loop_closures >= 1
    assert stream.resets <= 3, stream.reset_reasons  # the old stream reset ~70 times here
    assert set(stream.reset_reasons) <= {"loop_closure", "relocalisation"}
    assert stream.blends >= loop.stats.keyframe_switches - 1 - stream.resets
    ate_m, path_m = tracked_ate(tmp_path, oracle)
    assert path_m > 10.0 and ate_m < 0.05 * path_m


def write_video(path, frames: int = 150) -> None:
    from seqio import Sequence

    sequence = Sequence(str(render_sequence("loop2")))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    for k in range(frames):
        writer.write(cv2.cvtColor(sequence.rgb(k), cv2.COLOR_RGB2BGR))
    writer.release()


@pytest.mark.parametrize(("stop_signal", "exit_code"), [(signal.SIGTERM, 0), (signal.SIGINT, 130)])
def test_cli_video_realtime_tiny_model_streams_then_stops_cleanly(tmp_path, stop_signal, exit_code):
    video = tmp_path / "flight.avi"
    write_video(video)
    listener = Listener()
    out = tmp_path / "out"
    command = [sys.executable, "-m", "runtime.cli", "--video", str(video), "--realtime", "--model", str(TINY_MODEL)]
    command += [
        "--mavlink",
        f"udpout:127.0.0.1:{listener.port}",
        "--allow-unscaled",
        "--level-wait",
        "0",
        "-o",
        str(out),
    ]
    process = subprocess.Popen(
        command, cwd=tmp_path, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)}
    )
    # model loading, then 40 poses (the video lasts 5 s, so the signal stops it): counted, not slept for
    listener.wait_for("ODOMETRY", 40, timeout_s=120, alive=lambda: process.poll() is None)
    process.send_signal(stop_signal)
    _, stderr = process.communicate(timeout=60)
    reader = listener.close()
    assert process.returncode == exit_code, stderr
    summary = json.loads((out / "live_summary.json").read_text())
    assert summary["stopped_by"] == stop_signal.name
    for name in ("live_poses.tum", "trajectory.npy", "summary.json", "trajectory_tum.txt"):
        assert (out / name).is_file(), name
    odometry = reader.of_type("ODOMETRY")
    # the link sends the newest sample only: under load one may be replaced before it leaves
    assert len(odometry) == summary["links"]["mavlink"]["count"] >= 0.95 * summary["frames"]
    assert summary["frames"] >= 30
    assert np.all(np.diff([m.time_usec for m in odometry]) > 0)
    # every pose is of a video frame, in its recording time k/30 s (how many a loaded machine drops is not the point)
    frame_of = np.loadtxt(out / "live_poses.csv", delimiter=",", skiprows=1)[:, 2] * 30.0
    assert np.all(np.diff(frame_of) > 0) and np.allclose(frame_of, np.round(frame_of), atol=1e-3)
    assert reader.of_type("HEARTBEAT")
    assert "capture-to-send latency over" in stderr and "VISO_DELAY_MS" in stderr


def find_mavproxy() -> str | None:
    """MAVProxy from this interpreter's environment (CI calls pytest without activating it), else PATH."""
    beside = Path(sys.executable).with_name("mavproxy.py")
    return str(beside) if beside.is_file() else shutil.which("mavproxy.py")


@pytest.mark.skipif(find_mavproxy() is None, reason="MAVProxy is not installed")
def test_mavproxy_routes_the_stream_unchanged(tmp_path):
    listener = Listener()
    router_port = free_udp_port()
    router = subprocess.Popen(
        [
            find_mavproxy(),
            f"--master=udpin:127.0.0.1:{router_port}",
            f"--out=udpout:127.0.0.1:{listener.port}",
            "--daemon",
            "--non-interactive",
        ],
        cwd=tmp_path,  # MAVProxy writes its telemetry log (mav.tlog) into its working folder
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(2.0)
        from live_helpers import make_sample

        from runtime.outputs.link import parse_endpoint
        from runtime.outputs.mavlink import MavlinkConfig, MavlinkOutput

        output = MavlinkOutput(MavlinkConfig(parse_endpoint(f"udpout:127.0.0.1:{router_port}")))
        start = time.monotonic_ns()
        for seq in range(30):
            output.submit(make_sample(seq, start + seq * 33_333_333))
            time.sleep(0.033)
        time.sleep(0.5)
        output.close()
    finally:
        router.terminate()
        router.wait(timeout=10)
    odometry = listener.close().of_type("ODOMETRY")
    assert len(odometry) >= 25
    assert {m.frame_id for m in odometry} == {20} and {m.get_srcComponent() for m in odometry} == {197}


def test_missing_camera_is_one_error_line_and_exit_2(tmp_path):
    command = [sys.executable, "-m", "runtime.cli", "--camera", "/dev/video_vista_absent", "-o", str(tmp_path)]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert errors == [
        "vista-edge: error: camera /dev/video_vista_absent does not exist: check the cable and "
        "`v4l2-ctl --list-devices`"
    ]
    assert "Traceback" not in result.stderr


def test_cli_frontend_factory_runs_the_users_frontend_and_stamps_poses_with_the_recording_clock(tmp_path):
    """`--frontend-factory module:callable` through the real entry point; live_poses.tum is in recording time."""
    folder = render_sequence("loop2")
    out = tmp_path / "out"
    command = [sys.executable, "-m", "runtime.cli", "--tum", str(folder), "--realtime", "--duration", "6"]
    command += ["--frontend-factory", "live_factories:loop2_oracle", "--udp-json", f"127.0.0.1:{free_udp_port()}"]
    command += ["-q", "-o", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=180)
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "live_summary.json").read_text())
    # the user's frontend made the keyframes; how many frames a loaded machine tracks is not the point
    assert summary["tracked"] + summary["lost"] == summary["frames"] and summary["keyframes"] >= 1
    recorded = {
        round(float(line.split()[0]), 4) for line in (folder / "rgb.txt").read_text().splitlines() if line[0] != "#"
    }
    every_frame = np.loadtxt(out / "live_poses.csv", delimiter=",", skiprows=1, ndmin=2)[:, 2]  # lost ones too
    assert len(every_frame) == summary["frames"] and {round(float(s), 4) for s in every_frame} <= recorded
    stamps = np.loadtxt(out / "live_poses.tum", ndmin=2)[:, 0] if summary["tracked"] else np.zeros(0)
    assert len(stamps) == summary["tracked"] and {round(float(s), 4) for s in stamps} <= recorded
    if len(stamps) >= 10:  # enough to align: evaluated against the recording's ground truth
        assert summary["accuracy"]["stream_pairs"] == len(stamps)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("live_factories", "use package.module:callable"),
        ("no_such_module:f", "cannot import"),
        ("live_factories:not_callable", "no callable"),
    ],
)
def test_a_bad_frontend_factory_is_one_line_and_exit_2(tmp_path, spec, message):
    command = [sys.executable, "-m", "runtime.cli", "--tum", str(REPO / "samples" / "loop2_short"), "--realtime"]
    command += ["--frontend-factory", spec, "--udp-json", "127.0.0.1:9", "-q", "-o", str(tmp_path / "out")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert message in lines[-1] and "Traceback" not in result.stderr


def test_a_live_run_without_the_mavlink_extra_streams_udp_json(tmp_path):
    """`pip install -e '.[gpu]'` has no pymavlink: a run that streams UDP JSON must not need it."""
    out = tmp_path / "out"
    argv = ["--tum", str(REPO / "samples" / "loop2_short"), "--realtime", "--duration", "3"]
    argv += ["--udp-json", f"127.0.0.1:{free_udp_port()}", "-q", "-o", str(out)]
    script = f"import sys; sys.modules['pymavlink'] = None\nfrom runtime.cli import main\nsys.exit(main({argv!r}))"
    result = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and "pymavlink" not in result.stderr
    summary = json.loads((out / "live_summary.json").read_text())
    assert summary["frames"] > 0 and set(summary["links"]) == {"udp_json"}
