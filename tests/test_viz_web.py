"""`--viz web` as an operator sees it: a recorded run serves Rerun's web viewer, headless Chromium
(Debian's `chromium`, driven by Playwright) opens the printed address, and the viewer draws the map."""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import write_short_tum
from PIL import Image

from runtime.viz.scene import quality_rgb

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
INSTALL = (
    "install Debian's chromium to run it: sudo apt-get install -y chromium (the README's test command does as root)"
)
WEBGL_IN_SOFTWARE = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"]


def free_tcp_ports(count: int) -> list[int]:
    sockets = [socket.socket() for _ in range(count)]
    for sock in sockets:
        sock.bind(("127.0.0.1", 0))
    ports = [sock.getsockname()[1] for sock in sockets]
    for sock in sockets:
        sock.close()
    return ports


def wait_for_line(process: subprocess.Popen, pattern: str, timeout_s: float, seen: list[str]) -> re.Match:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if not line and process.poll() is not None:
            break
        seen.append(line)
        if match := re.search(pattern, line):
            return match
    raise AssertionError(f"no line matching {pattern!r} in:\n{''.join(seen)}")


MAP_VIEW = (slice(60, 760), slice(10, 900))  # rows, columns of the map view at 1280 x 800 (panels collapsed)


def viewport(png: Path) -> np.ndarray:
    return np.asarray(Image.open(png).convert("RGB"))[MAP_VIEW].astype(int)


def camera_pixels(png: Path) -> int:
    """Pixels of the camera frustum's colour (a recorded run's camera is drawn at full quality) in the map view."""
    colour = quality_rgb(np.array([100]))[0].astype(int)
    return int(np.count_nonzero(np.abs(viewport(png) - colour).max(axis=2) < 40))


def require_chromium() -> str:
    """Chromium's path; without it the test is skipped with the install line, but in CI (VISTA_EDGE_CI) it fails."""
    if CHROMIUM is not None:
        return CHROMIUM
    if os.environ.get("VISTA_EDGE_CI"):
        pytest.fail(f"chromium is missing in CI (VISTA_EDGE_CI is set): {INSTALL}")
    pytest.skip(f"chromium is not installed: {INSTALL}")


def test_web_viewer_shows_the_map_in_headless_chromium(tmp_path: Path) -> None:
    chromium = require_chromium()
    from playwright import sync_api  # a dev dependency

    tum = write_short_tum(tmp_path, 24)
    web_port, grpc_port = free_tcp_ports(2)
    command = [sys.executable, "-m", "runtime.cli", "--tum", str(tum), "-o", str(tmp_path / "out"), "-q"]
    command += ["--config", "tumrgbd", "--viz", f"web:{web_port}:{grpc_port}"]
    process = subprocess.Popen(command, cwd=tmp_path, stderr=subprocess.PIPE, text=True, env=os.environ)
    seen: list[str] = []
    try:
        address = wait_for_line(process, r"viz: open (http://\S+) in a browser", 120, seen).group(1)
        assert f":{web_port}/?url=rerun%2Bhttp://" in address and f":{grpc_port}/proxy" in address
        wait_for_line(process, r"the web viewer stays up until Ctrl-C", 300, seen)
        assert (tmp_path / "out" / "trajectory.npy").is_file()  # the run is done, its folder written
        local = re.sub(r"//[^:/]+:", "//127.0.0.1:", address)  # the browser runs on this machine
        shot = tmp_path / "viewer.png"
        with sync_api.sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=WEBGL_IN_SOFTWARE)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(local)
            page.wait_for_selector("canvas", timeout=60_000)
            deadline = time.monotonic() + 90
            while True:
                page.screenshot(path=shot)
                drawn = len(np.unique(viewport(shot).reshape(-1, 3), axis=0)) > 500
                if (camera_pixels(shot) > 50 and drawn) or time.monotonic() > deadline:
                    break
                time.sleep(2)
            browser.close()
        assert camera_pixels(shot) > 50, f"no camera drawn, see {shot}"
        colours = np.unique(viewport(shot).reshape(-1, 3), axis=0)
        assert len(colours) > 500  # the keyframes' points in the scene's colours, not an empty view
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        process.wait(timeout=60)
    assert process.returncode == 0, "".join(seen) + process.stderr.read()
