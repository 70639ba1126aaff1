"""`vista-edge doctor`: --json, exit codes, one cause line per provider that cannot start, interleaved timing (CPU)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import onnxruntime as ort
import pytest

from runtime.cli import main
from runtime.onnx import start_failures
from runtime.onnx.provider_timing import interleaved


class FakeSession:
    """Records the order of runs; each run moves the shared clock by this provider's cost."""

    def __init__(self, name: str, cost: float, log: list[str], clock: list[float]) -> None:
        self.name, self.cost, self.log, self.clock = name, cost, log, clock

    def run(self, _outputs, _feed):
        self.log.append(self.name)
        self.clock[0] += self.cost
        return [self.cost]


def test_providers_are_timed_in_turn_not_one_after_the_other() -> None:
    log: list[str] = []
    clock = [0.0]
    sessions = {
        name: {
            graph: FakeSession(f"{name}/{graph}", cost, log, clock) for graph in ("encoder", "decoder", "point_head")
        }
        for name, cost in (("cpu", 0.002), ("cuda", 0.001))
    }
    outputs, times = interleaved(sessions, {"encoder": {}, "decoder": {}, "point_head": {}}, 3, lambda: clock[0])
    encoder_runs = [entry for entry in log if entry.endswith("/encoder")]
    assert encoder_runs == ["cpu/encoder", "cuda/encoder"] * 4  # one warm-up, then 3 timed rounds, in turn
    assert log.index("cuda/point_head") > log.index("cpu/decoder")  # graph by graph
    assert times["cpu", "encoder"] == pytest.approx([2.0] * 3) and times["cuda", "decoder"] == pytest.approx([1.0] * 3)
    assert outputs["cuda", "point_head"] == [0.001]


def test_doctor_json_on_cpu(capsys) -> None:
    assert main(["doctor", "--repeat", "1", "--providers", "cpu", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)  # nothing but the object on stdout
    assert report["ok"] is True and report["problems"] == [] and report["cannot_start"] == []
    assert report["onnxruntime"] == ort.__version__ and report["would_use"] == ["cpu"]
    assert [(row["provider"], row["graph"], row["runs_on"]) for row in report["timings"]] == [
        ("cpu", "encoder", "cpu"),
        ("cpu", "decoder", "cpu"),
        ("cpu", "point_head", "cpu"),
    ]
    assert all(row["median_ms"] > 0 and row["max_error"] is None for row in report["timings"])
    assert report["load_average_before"] >= 0 and report["repeat"] == 1


def test_a_provider_that_cannot_start_is_one_cause_line_and_exit_1(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """A build that lists CUDA but cannot start it (here: the CPU build told it has CUDA)."""
    real = ort.get_available_providers()
    monkeypatch.setattr(ort, "get_available_providers", lambda: ["CUDAExecutionProvider", *real])
    monkeypatch.setattr(start_failures, "_ERRORS", {})
    assert main(["doctor", "--repeat", "1", "--providers", "cuda,cpu"]) == 1
    out, err = capsys.readouterr()
    problems = [line for line in out.splitlines() if line.startswith("problem: ")]
    assert problems == [
        "problem: cuda: libonnxruntime_providers_cuda.so missing: onnxruntime is not the GPU build: "
        "pip install -e '.[gpu]'"
    ]
    assert "EP Error" not in out + err and "[E:onnxruntime" not in out + err
    assert "cuda      " not in out  # a provider that did not start is not timed as if it ran


def test_doctor_json_names_the_cause(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    real = ort.get_available_providers()
    monkeypatch.setattr(ort, "get_available_providers", lambda: ["CUDAExecutionProvider", *real])
    assert main(["doctor", "--repeat", "1", "--providers", "cuda,cpu", "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False and len(report["problems"]) == 1
    assert report["cannot_start"] == [
        {
            "alias": "cuda",
            "problem": "libonnxruntime_providers_cuda.so missing: onnxruntime is not the GPU build",
            "fix": "pip install -e '.[gpu]'",
        }
    ]


def test_doctor_json_console_script_bad_input_is_exit_2(tmp_path: Path) -> None:
    script = Path(sys.executable).with_name("vista-edge")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run(
        [str(script), "doctor", "--json", "--providers", "tpu"], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [done.stderr.strip()]
    assert "unknown execution provider 'tpu'" in done.stderr
