"""vista_edge.phases: a hook that does nothing unless a watcher (the fault harness's launcher) installs one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import write_short_tum
from fault_harness import LAUNCHER

from vista_edge.phases import announce, watch, watcher

BIN = Path(sys.executable).parent
RUN_PHASES = ["start", "model", "frames", "final-pgo", "write", "done"]


@pytest.fixture
def unwatched():
    yield
    watch(None)


def test_nothing_happens_without_a_watcher_whatever_the_environment(unwatched, monkeypatch, capsys) -> None:
    monkeypatch.setenv("VISTA_EDGE_PHASES", "1")  # the variables the product once read
    monkeypatch.setenv("VISTA_EDGE_HOLD_PHASE", "start")
    assert watcher() is None
    announce("start")
    assert capsys.readouterr() == ("", "")


def test_a_watcher_hears_every_phase_until_it_leaves(unwatched) -> None:
    heard: list[str] = []
    watch(heard.append)
    assert watcher() == heard.append
    announce("model")
    announce("write")
    watch(None)
    announce("done")
    assert heard == ["model", "write"]


def test_the_console_script_prints_no_phase_and_the_launcher_prints_each(tmp_path: Path) -> None:
    (tmp_path / "tum").mkdir()
    tum = write_short_tum(tmp_path / "tum", 4)
    argv = ["--tum", str(tum), "--config", "tumrgbd", "-q"]
    plain = subprocess.run([str(BIN / "vista-edge"), *argv, "-o", str(tmp_path / "a")], capture_output=True, text=True)
    assert plain.returncode == 0, plain.stderr
    assert "phase:" not in plain.stderr
    launched = subprocess.run(
        [sys.executable, str(LAUNCHER), "vista-edge", *argv, "-o", str(tmp_path / "b")], capture_output=True, text=True
    )
    assert launched.returncode == 0, launched.stderr
    phases = [line for line in launched.stderr.splitlines() if line.startswith("vista-edge: phase: ")]
    assert phases == [f"vista-edge: phase: {name}" for name in RUN_PHASES]
    assert plain.stdout == launched.stdout


class _PhasedJob:
    """A keyframe job whose final work goes through two phases."""

    def build(self) -> _IdleBackend:
        return _IdleBackend()

    def finish(self, _backend: _IdleBackend, _info: object, control) -> str:
        control.phase("final-pgo")
        control.phase("write")
        return "written"


class _IdleBackend:
    """Asks for frames and gets none: the child waits in its inbox, not in a busy loop."""

    def wants_frame(self, _urgent: bool) -> bool:
        return True

    def take_frame(self, _frame: object) -> None:
        return None


@pytest.mark.parametrize("watched", [False, True])
def test_the_keyframe_process_waits_at_its_phases_only_for_a_watcher(watched: bool) -> None:
    """Unwatched, the child never waits for a go-ahead (it would wait far past the 30 s limit here)."""
    from runtime.keyframes.process import KeyframeProcess

    worker = KeyframeProcess(_PhasedJob())
    worker.wait_ready(lambda: False)
    heard: list[str] = []
    assert worker.stop({}, on_phase=heard.append if watched else None, timeout_s=30) == "written"
    assert heard == (["final-pgo", "write"] if watched else [])
