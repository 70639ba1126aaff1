"""A server that dies mid-flight and comes back: nothing is lost, the robot reconnects.

The Triton server (`vista-edge serve`, small per-robot cache so evictions happen too) is killed with
SIGKILL while a robot is running its keyframe work, then started again on the same port with an
empty cache. Without a local model the robot's calls wait and complete once the server is back;
with one, the local model answers meanwhile. Either way every result equals the local frontend's.
"""

from __future__ import annotations

import importlib.util
import json
import signal
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_MODEL
from test_triton_server import assert_same, images
from triton_helpers import ServeProcess, free_tcp_port

from runtime.onnx.frontend import OnnxFrontend
from runtime.triton.address import parse_address
from runtime.triton.client import TritonFrontend
from runtime.triton.resilient import ResilientFrontend

pytest.importorskip("tritonclient.grpc")
if importlib.util.find_spec("pytriton") is None:  # its tritonserver; .ci/run installs it (README, Develop)
    pytest.skip("needs nvidia-pytriton: pip install --no-deps 'nvidia-pytriton>=0.7'", allow_module_level=True)
KEYFRAMES = 8


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    serve = ServeProcess(free_tcp_port(), tmp_path_factory.mktemp("serve") / "serve.log", "--views-per-robot", "3")
    yield serve.start()
    serve.kill()


@pytest.fixture(scope="module")
def local():
    return OnnxFrontend(TINY_MODEL, providers="cpu")


def keyframe_work(frontend, shots: list[np.ndarray], done: list, killed: threading.Event | None = None) -> list:
    """Each keyframe: encode, pair with the previous one and with the first (an old view: evicted by then).

    After the third keyframe it waits for `killed`, so the fourth meets a dead server."""
    views, results = [], []
    for k, shot in enumerate(shots):
        if k == 3 and killed is not None:
            killed.wait(timeout=60)
        views.append(frontend.encode(shot))
        if k:
            results.append(frontend.associate(views[k], views[k - 1]))
            results.append(frontend.associate(views[k], views[0]))
        done.append(k)
    return results


def fly_through_an_outage(server, frontend, down_s: float) -> list:
    shots = images(5, KEYFRAMES)
    done: list[int] = []
    out: dict[str, list] = {}
    killed = threading.Event()
    robot = threading.Thread(target=lambda: out.update(results=keyframe_work(frontend, shots, done, killed)))
    robot.start()
    deadline = time.monotonic() + 60
    while len(done) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    killed_pid = server.process.pid
    server.kill()
    killed.set()
    time.sleep(down_s)
    server.start()
    assert not list(Path(tempfile.gettempdir()).glob(f"vista-edge-serve-{killed_pid}-*"))  # removed at the restart
    robot.join(timeout=120)
    assert not robot.is_alive() and len(done) == KEYFRAMES
    return out["results"]


def expected(local) -> list:
    return keyframe_work(local, images(5, KEYFRAMES), [])


def test_killed_server_the_keyframe_work_waits_and_goes_on_when_it_is_back(server, local):
    address = parse_address(f"{server.address}?timeout=2&retry=0.2")
    frontend = ResilientFrontend(TritonFrontend(address), local=None)
    results = fly_through_an_outage(server, frontend, down_s=1.0)
    for got, want in zip(results, expected(local), strict=True):
        assert_same(got, want, 1e-6)
    summary = frontend.remote_summary()
    assert summary["outages"] == 1 and summary["outage_seconds"] >= 1.0 and summary["local_calls"] == 0
    assert summary["calls_by_operation"]["put"]["calls"] > 0  # the restarted server got the views back
    assert not summary["still_down_at_end"]


def test_killed_server_the_local_model_answers_until_it_is_back(server, local):
    address = parse_address(f"{server.address}?timeout=2&retry=0.2")
    frontend = ResilientFrontend(TritonFrontend(address), local=OnnxFrontend(TINY_MODEL, providers="cpu"))
    results = fly_through_an_outage(server, frontend, down_s=1.0)
    for got, want in zip(results, expected(local), strict=True):
        assert_same(got, want, 1e-6)
    calls_after = frontend.remote.stats.calls
    view = frontend.encode(images(6, 1)[0])  # the server is back: this one goes remote
    assert frontend.remote.stats.calls == calls_after + 1 and view.view_id == KEYFRAMES
    summary = frontend.remote_summary()
    assert summary["outages"] == 1 and summary["local_calls"] > 0 and not summary["still_down_at_end"]


@pytest.mark.slow
def test_a_live_run_stopped_while_the_server_is_down_ends_in_one_line_and_keeps_its_poses(tmp_path):
    """No --model: keyframe work waits for the server; a stop then gives up the wait instead of hanging."""
    from fault_harness import SAMPLE, Run

    serve = ServeProcess(free_tcp_port(), tmp_path / "serve.log").start()
    out = tmp_path / "out"
    live = ("--tum", str(SAMPLE), "--realtime", "--udp-json", "127.0.0.1:9", "-o", str(out))
    run = Run("vista-edge", *live, "--frontend", serve.address)
    try:
        run.wait_for_phase("frames")
    finally:
        serve.kill()
    run.wait_for_line("Triton server unreachable")  # keyframe work now waits for the dead server (not a fixed sleep)
    run.send(signal.SIGTERM)
    started = time.monotonic()
    code = run.finish()
    assert code == 2 and time.monotonic() - started < 60
    errors = [line for line in run.lines if line.startswith("vista-edge: error: ")]
    assert len(errors) == 1 and "stopped while keyframe work waited for the Triton server" in errors[0], run.stderr
    assert "Traceback" not in run.stderr
    live = json.loads((out / "live_summary.json").read_text())
    assert live["frames"] > 0 and (out / "live_poses.tum").is_file() and (out / "live_poses.csv").is_file()
