"""Fault-suite helpers: run the real console scripts, act at announced phases, check what was left.

A run goes through `phase_launcher.py`, which installs a phase hook (`vista_edge.phases.watch`)
and then calls the console script's real `main`: it prints `vista-edge: phase: NAME` at each
boundary, and `Run.wait_for_phase` reads stderr until that line, so signals land at a known
phase without sleeps. With `hold=NAME` the run also waits at that boundary until the signal
arrives, so a stop "inside" a phase is deterministic.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from vista_edge.formats.tum import read_tum
from vista_edge.pointcloud import read_ply

LAUNCHER = Path(__file__).with_name("phase_launcher.py")
SAMPLE = REPO / "samples" / "loop2_short"
RUN_TIMEOUT_S = 120
SMALL_FILES = ("trajectory_tum.txt", "summary.json", "trajectory.npy", "scales.npy", "intrinsics.npy", "view_graph.npz")
LARGE_FILES = ("depths.npy", "confs.npz", "pointcloud.ply")
ALL_FILES = (*SMALL_FILES, "trajectory.png", *LARGE_FILES)


def short_tum(folder: Path, frames: int) -> Path:
    """The first `frames` frames of the bundled sample as a TUM folder."""
    (folder / "rgb").mkdir(parents=True)
    lines = [line for line in (SAMPLE / "rgb.txt").read_text().splitlines() if not line.startswith("#")][:frames]
    for line in lines:
        shutil.copy(SAMPLE / line.split()[1], folder / line.split()[1])
    (folder / "rgb.txt").write_text("\n".join(lines) + "\n")
    return folder


def file_size_limit(limit_bytes: int) -> Callable[[], None]:
    """A preexec_fn giving the child a file-size limit (a full disk for every file larger than it)."""

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


class Run:
    """A console script in its own session, stderr collected line by line in a thread."""

    def __init__(
        self,
        script: str,
        *args: str,
        hold: str = "",
        preexec_fn: Callable[[], None] | None = None,
    ) -> None:
        held = [f"--hold={hold}"] if hold else []  # comma-separated phases
        self.process = subprocess.Popen(
            [sys.executable, str(LAUNCHER), *held, script, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=preexec_fn,
        )
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self.lines.append("")  # end of stream
            self._changed.notify_all()

    def wait_for_line(self, fragment: str, timeout: float = RUN_TIMEOUT_S) -> None:
        with self._changed:
            found = self._changed.wait_for(
                lambda: any(fragment in line for line in self.lines) or self.process.poll() is not None, timeout
            )
        assert found and any(fragment in line for line in self.lines), f"no {fragment!r} in {self.lines}"

    def wait_for_phase(self, name: str) -> None:
        self.wait_for_line(f"phase: {name}")

    def send(self, number: signal.Signals) -> None:
        self.process.send_signal(number)

    def finish(self) -> int:
        """Exit code; also checks that the run left no process behind in its session."""
        try:
            self.process.wait(RUN_TIMEOUT_S)
        finally:
            if self.process.poll() is None:
                os.killpg(self.process.pid, signal.SIGKILL)
        self._reader.join(10)
        self.stdout = self.process.stdout.read() if self.process.stdout else ""
        assert not session_processes(self.process.pid), "processes left behind"
        return self.process.returncode

    @property
    def stderr(self) -> str:
        return "\n".join(self.lines)


def session_processes(session_id: int) -> list[int]:
    """Pids of live processes whose session is `session_id` (zombies excluded)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == session_id and fields[0] != "Z":  # fields: state, ppid, pgrp, session
            found.append(int(stat.parent.name))
    return found


def run_to_end(script: str, *args: str, **kwargs) -> Run:
    run = Run(script, *args, **kwargs)
    run.finish()
    return run


def assert_one_line_error(run: Run, fragment: str, program: str = "vista-edge") -> None:
    assert run.process.returncode == 2, run.stderr
    errors = [line for line in run.lines if "error" in line]
    assert len(errors) == 1 and errors[0].startswith(f"{program}: error: ") and fragment in errors[0], run.stderr
    assert "Traceback" not in run.stderr


def strict_json(path: Path) -> dict:
    """JSON that JavaScript's JSON.parse would accept (no NaN / Infinity)."""

    def reject(constant: str) -> None:
        raise AssertionError(f"{path} holds {constant}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=reject)


def assert_no_temporaries(folder: Path) -> None:
    """No hidden file in the folder, no staging folder or write probe of ours beside it."""
    if folder.is_dir():
        hidden = [entry.name for entry in folder.iterdir() if entry.name.startswith(".")]
        assert not hidden, hidden
    ours = [entry.name for entry in folder.parent.iterdir() if entry.name.startswith(".") and ".vista-" in entry.name]
    assert not ours, ours


def check_run_folder(folder: Path, expected: tuple[str, ...] = ALL_FILES) -> dict:
    """Every expected file parses and they agree on the keyframe count; returns summary.json."""
    assert sorted(entry.name for entry in folder.iterdir()) == sorted(expected)
    assert_no_temporaries(folder)
    summary = strict_json(folder / "summary.json")
    n = summary["keyframes"]
    poses = np.load(folder / "trajectory.npy")
    assert poses.shape == (n, 4, 4)
    assert np.load(folder / "scales.npy").shape == (n, 1)
    assert np.load(folder / "intrinsics.npy").shape == (n, 3, 3)
    graph = np.load(folder / "view_graph.npz", allow_pickle=True)
    assert sorted(graph["view_graph"].item()) == list(range(n))
    tum_text = (folder / "trajectory_tum.txt").read_text()
    if n:
        assert np.allclose(read_tum(folder / "trajectory_tum.txt").world_T_cam, poses, atol=1e-5)
    else:
        assert tum_text == ""
    if "depths.npy" in expected:
        assert np.load(folder / "depths.npy").shape == (n, 224, 224)
    if "confs.npz" in expected:
        assert np.load(folder / "confs.npz")["confs"].shape == (n, 224, 224)
    if "pointcloud.ply" in expected:
        with open(folder / "pointcloud.ply", "rb") as handle:
            xyz, rgb = read_ply(handle)
        assert len(xyz) == len(rgb)
    if "trajectory.png" in expected:
        assert (folder / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return summary


@contextmanager
def tmpfs(path: Path, options: str = "size=64m") -> Iterator[Path]:
    """`path` as the mount point of a fresh tmpfs (an SD card, a USB stick, a docker volume as -o).

    Mounting needs root (CI runs as root); elsewhere the test is skipped, saying so.
    """
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip()}): the mount-point cases need root, as in CI")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=True)


def read_only_folder(path: Path) -> tuple[Path, Callable[[], None]]:
    """An existing folder nobody may write in, even root; returns it and its clean-up.

    Tests run as root, for whom chmod changes nothing: a read-only tmpfs where mounting is
    allowed, else /sys (sysfs takes no new files).
    """
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)], capture_output=True)
    if mounted.returncode == 0:
        return path, lambda: subprocess.run(["umount", str(path)], check=True)
    if os.geteuid() != 0:
        path.chmod(0o555)
        return path, lambda: path.chmod(0o755)
    return Path("/sys"), lambda: None
