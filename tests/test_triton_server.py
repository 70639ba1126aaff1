"""A real Triton server on loopback (`vista-edge serve`, PyTriton's tritonserver) and robots on tritonclient.

The remote frontend must be the local one with a network in between: fp32 on the wire gives the
local `OnnxFrontend`'s results (≤ 1e-6), fp16 halves the large tensors; robots that share a server
never see each other's views; a recorded run through `--frontend triton://…` writes the local run's
trajectory; a server that is not there is one line and exit 2.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import threading

import numpy as np
import pytest
from conftest import SAMPLE, TINY_MODEL, write_short_tum
from triton_helpers import ServeProcess, free_tcp_port

from runtime.onnx.frontend import OnnxFrontend
from runtime.triton.address import parse_address
from runtime.triton.client import TritonFrontend

pytest.importorskip("tritonclient.grpc")
if importlib.util.find_spec("pytriton") is None:  # its tritonserver; .ci/run installs it (README, Develop)
    pytest.skip("needs nvidia-pytriton: pip install --no-deps 'nvidia-pytriton>=0.7'", allow_module_level=True)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    serve = ServeProcess(free_tcp_port(), tmp_path_factory.mktemp("serve") / "serve.log").start()
    yield serve
    if serve.process is not None:
        assert serve.stop() == 0


@pytest.fixture(scope="module")
def local():
    return OnnxFrontend(TINY_MODEL, providers="cpu")


def images(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for _ in range(count)]


PAIRS = ((1, 0, None), (2, 1, None), (2, 0, 0.999), (3, 2, None), (3, 0, None))  # (i, j, min_pose_conf)


def run_pairs(frontend, views) -> list:
    return [frontend.associate(views[i], views[j], min_pose_conf=c) for i, j, c in PAIRS]


def assert_same(remote, local, tol: float) -> None:
    assert remote.has_points == local.has_points
    assert np.abs(remote.pose_ij - local.pose_ij).max() <= tol and np.abs(remote.pose_ji - local.pose_ji).max() <= tol
    assert abs(remote.conf_ij - local.conf_ij) <= tol and abs(remote.conf_ji - local.conf_ji) <= tol
    if local.has_points:
        for name in ("pts3d_i", "conf_i", "pts3d_j", "conf_j"):
            assert np.abs(getattr(remote, name) - getattr(local, name)).max() <= tol, name


def test_fp32_wire_gives_the_local_frontends_results(server, local):
    remote = TritonFrontend(parse_address(server.address))
    remote.check()
    shots = images(0, 4)
    remote_views, local_views = [remote.encode(x) for x in shots], [local.encode(x) for x in shots]
    for a, b in zip(remote_views, local_views, strict=True):
        assert np.abs(a.tokens - b.tokens).max() <= 1e-6
    expected = run_pairs(local, local_views)
    assert not all(pair.has_points for pair in expected)  # the skipped point head is covered
    for got, want in zip(run_pairs(remote, remote_views), expected, strict=True):
        assert_same(got, want, 1e-6)


def test_fp16_wire_halves_the_large_tensors(server, local):
    bytes_down = {}
    for wire in ("fp32", "fp16"):
        remote = TritonFrontend(parse_address(f"{server.address}?wire={wire}"))
        views = [remote.encode(x) for x in images(1, 2)]
        pair = remote.associate(views[1], views[0])
        bytes_down[wire] = remote.stats.by_op["pair"][2]
    want = local.associate(*[local.encode(x) for x in reversed(images(1, 2))])
    assert np.abs(pair.pts3d_i - want.pts3d_i).max() <= 2e-3 * np.abs(want.pts3d_i).max()
    assert np.abs(pair.conf_j - want.conf_j).max() <= 2e-3 * np.abs(want.conf_j).max()
    assert np.abs(pair.pose_ij - want.pose_ij).max() <= 1e-6  # poses stay fp32 on the wire
    pose_bytes = 2 * 12 * 4 + 2 * 4 + 2 * 8
    assert (bytes_down["fp32"] - pose_bytes) == 2 * (bytes_down["fp16"] - pose_bytes)


def test_three_concurrent_robots_never_see_each_others_views(server, local):
    """Same view ids, different images, at the same time: each robot gets its own answers."""
    expected = {}
    for robot in range(3):
        views = [local.encode(x) for x in images(10 + robot, 4)]
        expected[robot] = run_pairs(local, views)
    results: dict[int, list] = {}
    errors: list[BaseException] = []

    def fly(robot: int) -> None:
        try:
            remote = TritonFrontend(parse_address(server.address))
            views = [remote.encode(x) for x in images(10 + robot, 4)]
            results[robot] = run_pairs(remote, views) + run_pairs(remote, views)  # twice: interleaved with the others
        except BaseException as err:  # re-raised below
            errors.append(err)

    threads = [threading.Thread(target=fly, args=(robot,)) for robot in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert not errors
    for robot in range(3):
        for got, want in zip(results[robot], expected[robot] * 2, strict=True):
            assert_same(got, want, 1e-6)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "runtime.cli", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)  # in the test's own folder


@pytest.mark.parametrize(
    ("frontend", "message"),
    [
        ("triton://127.0.0.1:{port}", "vista-edge: error: cannot reach the Triton server (triton://127.0.0.1:{port}"),
        ("triton://127.0.0.1", "vista-edge: error: bad --frontend 'triton://127.0.0.1': use triton://HOST:PORT"),
    ],
)
def test_a_bad_server_address_is_one_line_and_exit_2(tmp_path, frontend, message):
    port = free_tcp_port()
    result = run_cli("--tum", str(SAMPLE), "-o", str(tmp_path / "out"), "-q", "--frontend", frontend.format(port=port))
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if not line.startswith("vista-edge: warning")]
    assert len(lines) == 1 and lines[0].startswith(message.format(port=port)), result.stderr


def trajectory(folder) -> np.ndarray:
    return np.loadtxt(folder / "trajectory_tum.txt")


@pytest.mark.slow
def test_a_recorded_run_through_triton_writes_the_local_runs_trajectory(server, tmp_path):
    (tmp_path / "tum").mkdir()
    tum = write_short_tum(tmp_path / "tum", 40)
    local_run = run_cli("--tum", str(tum), "-o", str(tmp_path / "local"), "-q", "--providers", "cpu")
    assert local_run.returncode == 0, local_run.stderr
    remote_run = run_cli("--tum", str(tum), "-o", str(tmp_path / "remote"), "--frontend", server.address)
    assert remote_run.returncode == 0, remote_run.stderr
    local_poses, remote_poses = trajectory(tmp_path / "local"), trajectory(tmp_path / "remote")
    assert local_poses.shape == remote_poses.shape and len(local_poses) > 5
    assert np.array_equal(local_poses[:, 0], remote_poses[:, 0])  # the same keyframes
    assert np.abs(local_poses[:, 1:] - remote_poses[:, 1:]).max() <= 1e-5
    remote = json.loads((tmp_path / "remote" / "summary.json").read_text())["remote"]
    assert remote["outages"] == 0 and remote["local_calls"] == 0 and remote["calls"] >= len(remote_poses)
    assert remote["bytes_up_per_keyframe"] >= 224 * 224 * 3 and remote["latency_ms_median"] > 0
    assert "remote: " + server.address in remote_run.stderr


@pytest.mark.slow
def test_a_live_replay_through_triton_writes_the_local_replays_keyframes(server, tmp_path):
    """Paced slowly enough that the keyframe process sees every frame, a live replay is deterministic.

    The loop ends at the last frame whether or not the keyframe process has taken it, so the
    recording ends on a still camera (its last image three more times: no motion, no keyframe)."""
    (tmp_path / "tum").mkdir()
    tum = write_short_tum(tmp_path / "tum", 12)
    stamp, name = (tum / "rgb.txt").read_text().splitlines()[-1].split()
    still = [f"{float(stamp) + k / 30:.6f} {name}" for k in range(1, 4)]
    (tum / "rgb.txt").write_text((tum / "rgb.txt").read_text() + "\n".join(still) + "\n")
    replay = ("--tum", str(tum), "--realtime", "--realtime-speed", "0.03", "-q")  # 1.1 s a frame: keeps up on 2 cores
    local_run = run_cli(*replay, "-o", str(tmp_path / "local"), "--providers", "cpu")
    assert local_run.returncode == 0, local_run.stderr
    remote_run = run_cli(*replay, "-o", str(tmp_path / "remote"), "--frontend", server.address)
    assert remote_run.returncode == 0, remote_run.stderr
    local_poses, remote_poses = trajectory(tmp_path / "local"), trajectory(tmp_path / "remote")
    assert local_poses.shape == remote_poses.shape and len(local_poses) > 5
    assert np.array_equal(local_poses[:, 0], remote_poses[:, 0])
    assert np.abs(local_poses[:, 1:] - remote_poses[:, 1:]).max() <= 1e-5
    remote = json.loads((tmp_path / "remote" / "summary.json").read_text())["remote"]
    assert remote["outages"] == 0 and remote["calls"] > 0


def test_serve_on_a_busy_port_or_a_missing_model_is_one_line_and_exit_2(server, tmp_path):
    busy = run_cli("serve", str(TINY_MODEL), "--port", str(server.port), "--address", "127.0.0.1")
    assert busy.returncode == 2
    assert busy.stderr.strip().startswith(f"vista-edge: error: cannot listen on 127.0.0.1:{server.port} (")
    assert busy.stderr.strip().endswith("choose another --port") and len(busy.stderr.strip().splitlines()) == 1
    missing = run_cli("serve", str(tmp_path / "none"), "--port", str(free_tcp_port()))
    assert missing.returncode == 2 and len(missing.stderr.strip().splitlines()) == 1
    assert "model folder" in missing.stderr
