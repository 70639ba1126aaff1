"""Shared test fixtures: where the company's shared fixtures live, and small helpers."""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from vista_edge.program import StderrHandler, configure

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "loop2_short"


def _find_shared() -> Path:
    candidates = [os.environ.get("VISTA_SHARED_DIR"), REPO.parent / "shared", Path("/work/shared")]
    for candidate in candidates:
        if candidate and (Path(candidate) / "fixtures" / "OFFICIAL_FACTS.md").is_file():
            return Path(candidate)
    raise RuntimeError("shared fixtures not found: set VISTA_SHARED_DIR to the folder holding fixtures/ and tools/")


SHARED = _find_shared()
FIXTURES = SHARED / "fixtures"
TINY_A = FIXTURES / "sta_tiny_a"
SCENES_TOOL = SHARED / "tools" / "scenes"
EUROC_MICRO = SHARED / "data" / "euroc_v1_01_easy_micro"
TINY_MODEL = REPO / "models" / "tiny"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return SHARED


@pytest.fixture(autouse=True)
def own_working_directory(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test starts in a fresh empty folder: a run without `-o` writes its default `out/run` there, and
    the relative `pretrains/ORBvoc.txt` of the presets is never a file a user's earlier runs left in the clone."""
    folder = tmp_path_factory.mktemp("cwd")
    monkeypatch.chdir(folder)
    return folder


@pytest.fixture(autouse=True)
def no_channel_left() -> Iterator[None]:
    """An entry point called in-process leaves its stderr handler behind: take it off after each test,
    so that no later test sees lines it did not set up (`channel`)."""
    yield
    root = logging.getLogger()
    for handler in [handler for handler in root.handlers if isinstance(handler, StderrHandler)]:
        root.removeHandler(handler)


@pytest.fixture
def channel() -> None:
    """Lines on stderr as an entry point prints them (`vista_edge.program.configure`), for a test that
    calls a library function directly."""
    configure()


def write_short_tum(folder: Path, frames: int) -> Path:
    """The first `frames` frames of the bundled sample, as a TUM folder at `folder`."""
    (folder / "rgb").mkdir()
    lines = [line for line in (SAMPLE / "rgb.txt").read_text().splitlines() if not line.startswith("#")][:frames]
    for line in lines:
        shutil.copy(SAMPLE / line.split()[1], folder / line.split()[1])
    (folder / "rgb.txt").write_text("\n".join(lines) + "\n")
    return folder
