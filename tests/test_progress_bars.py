"""Progress bars of `vista-export` and `vista-edge vocab build`: on a terminal only, or plain lines when asked."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
from pathlib import Path

from conftest import REPO
from test_loops_cli import _write_images

from vista_edge.progress_bar import ProgressBar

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
    assert shown.startswith(b"\x1b[Kexport decoder (fp32)") and b"vista-export [" not in shown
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
    bar = ProgressBar(1000, "job", enabled=True, stream=stream)
    for k in range(1000):
        bar.begin(f"item {k}")
        bar.advance()
    bar.close()
    lines = stream.getvalue().splitlines()
    assert 15 <= len(lines) <= 21 and lines[0] == "job [1/1000] item 0" and "\r" not in stream.getvalue()


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_echo_clears_the_bar_prints_and_redraws(capsys) -> None:
    stream = Terminal()
    bar = ProgressBar(2, "job", stream=stream)
    bar.begin("first")
    bar.echo("a line")
    bar.advance()
    bar.close()
    assert capsys.readouterr().out == "a line\n"
    drawn = stream.getvalue()
    assert drawn.startswith("\rjob [--------------------] 0/2 first") and "\r\033[K" in drawn
    assert "] 1/2 first" in drawn and drawn.endswith("\r\033[K")
