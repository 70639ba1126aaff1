"""The README's set-up commands as a newcomer runs them: CI runs the same test command, which needs no root."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from conftest import REPO


def readme_blocks(section: str) -> list[str]:
    """The code blocks of one README section ("Set up", "Develop"), in order."""
    text = (REPO / "README.md").read_text().split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return [block.strip() for block in text.split("```")[1::2]]


def test_the_readme_has_one_set_up_command_and_one_test_command() -> None:
    """A fresh machine needs two lines: Set up's install-and-sample command, Develop's test command."""
    (install,) = readme_blocks("Set up")
    (tests,) = readme_blocks("Develop")
    assert install.startswith("python3.11 -m venv .venv && ") and "vista-edge --tum samples/" in install
    assert "\n" not in install and "\n" not in tests and tests.endswith(".venv/bin/python -m pytest")


def test_ci_runs_the_readmes_test_command_verbatim_with_the_ci_flag() -> None:
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert ci[-1] == readme_blocks("Develop")[0]
    assert "export VISTA_EDGE_CI=1" in ci


def test_the_chromium_step_neither_needs_root_nor_stops_the_command(tmp_path: Path) -> None:
    """A user without root and without chromium: apt-get is not tried, and the command goes on to the tests."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "id").write_text("#!/bin/sh\necho 1000\n")
    (bin_dir / "apt-get").write_text(f"#!/bin/sh\n: > {tmp_path / 'apt-get-ran'}\nexit 100\n")
    for tool in bin_dir.iterdir():
        tool.chmod(0o755)
    chromium_step = readme_blocks("Develop")[0].split("; python3.11", 1)[0]
    env = {**os.environ, "PATH": str(bin_dir)}  # no chromium on it, even where one is installed
    for user in ("non-root", "root whose install fails"):
        if user.startswith("root"):
            (bin_dir / "id").write_text("#!/bin/sh\necho 0\n")
        done = subprocess.run(
            ["/bin/bash", "-c", f"{chromium_step}; echo went-on"], env=env, capture_output=True, text=True
        )
        assert done.returncode == 0 and done.stdout.strip().endswith("went-on"), (user, done.stderr)
        assert (tmp_path / "apt-get-ran").exists() == user.startswith("root"), user
