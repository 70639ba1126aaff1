"""Progress bars of `vista-export` and `vista-edge vocab build`: tqdm on a terminal, plain lines off one when asked."""

from __future__ import annotations

import io
import logging
import os
import pty
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

from conftest import REPO
from test_loops_cli import _write_images

from runtime.recorded.progress import ProgressLine
from vista_edge.program import StderrHandler
from vista_edge.progress import StepBar

BIN = Path(sys.executable).parent


def on_terminal(argv: list[str], cwd: Path) -> tuple[int, bytes]:
    """Run a script with stdout and stderr on a pseudo-terminal; its exit code and everything it wrote."""
    controller, terminal = pty.openpty()
    process = subprocess.Popen(
        argv, cwd=cwd, stdout=terminal, stderr=terminal, env={**os.environ, "PYTHONPATH": str(REPO)}
    )
    os.close(terminal)
    written = b""
    while True:
        try:
            chunk = os.read(controller, 65536)
        except OSError:  # the terminal closed: the process has exited
            break
        if not chunk:
            break
        written += chunk
    os.close(controller)
    return process.wait(timeout=300), written


def on_pipe(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=cwd, capture_output=True, timeout=300, check=False)


def test_export_draws_a_bar_of_its_stages_on_a_terminal(tmp_path: Path) -> None:
    code, written = on_terminal([str(BIN / "vista-export"), "--tiny", "-o", str(tmp_path / "tiny")], tmp_path)
    assert code == 0, written.decode(errors="replace")
    assert b"\rvista-export [" in written and b"] 6/6 " in written and b"export decoder: trace" in written
    for stage in (b"export encoder", b"export decoder", b"export point_head", b"verify against PyTorch"):
        assert stage in written
    lines = written.replace(b"\r\n", b"\n").split(b"\n")
    stage_line = next(line for line in lines if b"export decoder (fp32)  " in line)
    shown = stage_line.rsplit(b"\r", 1)[-1]  # what the terminal keeps of the line: the bar was cleared first
    assert shown.startswith(b"export decoder (fp32)") and b"vista-export [" not in shown
    assert lines[-2].endswith(b"use it with OnnxFrontend('" + str(tmp_path / "tiny").encode() + b"')")


def test_export_on_a_pipe_prints_only_its_stage_lines(tmp_path: Path) -> None:
    run = on_pipe([str(BIN / "vista-export"), "--tiny", "--no-verify", "-o", str(tmp_path / "tiny")], tmp_path)
    assert run.returncode == 0, run.stderr
    assert b"\r" not in run.stdout + run.stderr and b"\x1b" not in run.stdout + run.stderr
    assert b"vista-export [" not in run.stderr
    assert [line.split()[0] for line in run.stdout.splitlines()[:5]] == [
        b"generate",
        b"export",
        b"export",
        b"export",
        b"write",
    ]


def test_vocab_build_draws_a_bar_on_a_terminal(tmp_path: Path) -> None:
    _write_images(tmp_path)
    argv = [str(BIN / "vista-edge"), "vocab", "build", str(tmp_path / "*.png"), "-o", str(tmp_path / "v.txt")]
    code, written = on_terminal([*argv, "-k", "3", "-L", "2"], tmp_path)
    assert code == 0, written.decode(errors="replace")
    assert b"\rvista-edge vocab [" in written and b"] 6/6 " in written  # 4 images, clustering, writing
    assert b"cluster level 2/2" in written and b"ORB " in written
    assert b"words from" in written


def test_vocab_build_with_progress_on_a_pipe_writes_plain_lines(tmp_path: Path) -> None:
    _write_images(tmp_path)
    argv = [str(BIN / "vista-edge"), "vocab", "build", str(tmp_path / "*.png"), "-o", str(tmp_path / "v.txt")]
    forced = on_pipe([*argv, "-k", "3", "-L", "2", "--progress"], tmp_path)
    assert forced.returncode == 0, forced.stderr
    lines = forced.stderr.decode().splitlines()
    assert (
        lines[0].startswith("vista-edge vocab [1/6] ORB ")
        and lines[-1] == f"vista-edge vocab [6/6] write {tmp_path / 'v.txt'}"
    )
    assert "vista-edge vocab [5/6] cluster" in lines and b"\r" not in forced.stderr and b"\x1b" not in forced.stderr
    quiet = on_pipe([*argv, "-k", "3", "-L", "2"], tmp_path)
    assert quiet.returncode == 0 and quiet.stderr == b""  # off a terminal, nothing unless asked
    assert quiet.stdout == forced.stdout


def test_plain_lines_stay_few_on_long_jobs() -> None:
    stream = io.StringIO()
    bar = StepBar(1000, "job", enabled=True, stream=stream)
    for k in range(1000):
        bar.begin(f"item {k}")
        bar.advance()
    bar.close()
    lines = stream.getvalue().splitlines()
    assert 15 <= len(lines) <= 21 and lines[0] == "job [1/1000] item 0" and "\r" not in stream.getvalue()


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_echo_clears_the_bar_prints_and_redraws(capsys, monkeypatch) -> None:
    stream = Terminal()
    monkeypatch.setattr(sys, "stderr", stream)  # the bar's terminal, shared with stdout as on a real one
    bar = StepBar(2, "job")
    bar.begin("first")
    bar.echo("a line")
    bar.advance()
    bar.close()
    assert capsys.readouterr().out == "a line\n"
    drawn = stream.getvalue().split("\r")
    assert drawn[1] == "job [--------------------] 0/2 " and drawn[2].startswith("job [--------------------] 0/2 first")
    cleared = [k for k, part in enumerate(drawn) if part and not part.strip()]  # the line blanked: echo, close
    redrawn = next(part for part in drawn[cleared[0] + 1 :] if part)
    assert len(cleared) == 2 and redrawn.startswith("job [--------------------] 0/2 first")
    assert any(re.match(r"job \[#{10}-{10}\] 1/2 first", part) for part in drawn) and drawn[-1] == ""


class _Slam:
    """What the progress line reads of a run: `stats()`."""

    def __init__(self) -> None:
        self.frames = 0

    def stats(self) -> SimpleNamespace:
        return SimpleNamespace(frames=self.frames, keyframes=3, loops_accepted=1, last_pgo_seconds=0.01)


def _run_frames(progress: ProgressLine, frames: int) -> None:
    slam = _Slam()
    for index in range(frames):
        slam.frames = index + 1
        progress.update(slam, SimpleNamespace(frame_index=index))
    progress.close()


def test_the_recorded_run_off_a_terminal_prints_a_plain_line_every_100_frames() -> None:
    stream = io.StringIO()
    _run_frames(ProgressLine(250, stream=stream), 250)
    lines = stream.getvalue().splitlines()
    pattern = r"\[(\d+)/250\] +(\d+)% +[\d.]+ fps \| keyframes 3 \| loops 1 \| last PGO 0\.01 s"
    assert [re.fullmatch(pattern, line).groups() for line in lines] == [("100", "40"), ("200", "80")]
    assert "\r" not in stream.getvalue() and "\x1b" not in stream.getvalue()


def test_the_recorded_run_on_a_terminal_keeps_its_last_bar_and_prints_log_lines_above_it(monkeypatch, channel) -> None:
    stream = Terminal()
    monkeypatch.setattr(sys, "stderr", stream)
    progress = ProgressLine(4)
    slam = _Slam()
    slam.frames = 1
    progress.update(slam, SimpleNamespace(frame_index=0))
    logging.getLogger("runtime.sources.recorded").warning("skipping bad frame 2")
    _run_frames(progress, 4)
    ours = [handler for handler in logging.getLogger().handlers if isinstance(handler, StderrHandler)]
    assert len(ours) == 1  # the channel's handler is back once the bar is gone
    drawn = stream.getvalue()
    before, after = drawn.split("vista-edge: warning: skipping bad frame 2\n")  # once, on a line of its own
    assert before.startswith("\r[0/4]   0% ") and not before.split("\r")[-1].strip()
    last = after.split("\r")[-1]  # what stays on the terminal (padded with spaces over a longer drawing)
    assert last.endswith("\n") and re.fullmatch(
        r"\[4/4\] 100% +[\d.]+ fps \| keyframes 3 \| loops 1 \| last PGO 0\.01 s", last.rstrip()
    )
