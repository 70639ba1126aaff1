"""A V4L2 camera (`--camera /dev/video0` or an index) through OpenCV, latest frame only.

MJPG at the requested size and rate, each checked after setting (drivers silently pick
the nearest mode), a driver buffer of one, and a grabber thread that always hands over the
newest frame and counts the ones the frame loop was too slow for. Capture time is the
kernel's buffer timestamp (`CAP_PROP_POS_MSEC`, CLOCK_MONOTONIC on Linux), or the host
clock when the driver reports 0. An unplugged camera is reopened every second; the run
goes on and keeps its trajectory.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2

from runtime.sources.base import Frame
from runtime.sources.capture_thread import CaptureThreadSource
from vista_edge.errors import CameraError

log = logging.getLogger(__name__)

REOPEN_S = 1.0
# A kernel stamp further than this from the host clock is from another clock: use the host's.
MAX_CLOCK_GAP_NS = 2_000_000_000
FAILED_READS_BEFORE_REOPEN = 10


@dataclass(frozen=True)
class CameraRequest:
    device: str
    width: int = 640
    height: int = 480
    fps: float = 30.0


def _device_argument(device: str) -> int | str:
    return int(device) if device.isdigit() else device


def open_capture(request: CameraRequest) -> Any:
    """cv2.VideoCapture on the V4L2 backend, configured; CameraError when missing or busy."""
    target = _device_argument(request.device)
    if isinstance(target, str) and not os.path.exists(target):
        raise CameraError(f"camera {target} does not exist: check the cable and `v4l2-ctl --list-devices`")
    capture = cv2.VideoCapture(target, cv2.CAP_V4L2)
    if not capture.isOpened():
        capture.release()
        raise CameraError(
            f"cannot open camera {request.device}: it is busy (another program uses it) or not a capture device"
        )
    capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"))
    capture.set(cv2.CAP_PROP_FRAME_WIDTH, request.width)
    capture.set(cv2.CAP_PROP_FRAME_HEIGHT, request.height)
    capture.set(cv2.CAP_PROP_FPS, request.fps)
    capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    return capture


def check_mode(capture: Any, request: CameraRequest) -> list[str]:
    """Warnings for every setting the driver did not take (size, rate, MJPG)."""
    warnings = []
    width, height = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if (width, height) != (request.width, request.height):
        warnings.append(f"camera gives {width}x{height}, not the requested {request.width}x{request.height}")
    fps = capture.get(cv2.CAP_PROP_FPS)
    if fps > 0 and abs(fps - request.fps) > 0.5:
        warnings.append(f"camera runs at {fps:g} fps, not the requested {request.fps:g}")
    fourcc = int(capture.get(cv2.CAP_PROP_FOURCC))
    if fourcc and fourcc != cv2.VideoWriter_fourcc(*"MJPG"):
        code = "".join(chr((fourcc >> (8 * k)) & 0xFF) for k in range(4))
        warnings.append(f"camera streams {code!r}, not MJPG (higher USB load, possibly a lower rate)")
    return warnings


def capture_time_ns(kernel_ms: float, host_ns: int) -> int:
    """The kernel buffer time when the driver gives one on the host's clock, else the host time."""
    if kernel_ms <= 0:
        return host_ns
    kernel_ns = round(kernel_ms * 1e6)
    return kernel_ns if abs(kernel_ns - host_ns) < MAX_CLOCK_GAP_NS else host_ns


class V4L2Source(CaptureThreadSource):
    """Live frames from a V4L2 camera; see the module docstring."""

    def __init__(self, request: CameraRequest, opener: Callable[[CameraRequest], Any] = open_capture) -> None:
        self.request = request
        self.name = f"camera {request.device}"
        self._opener = opener
        self._capture = opener(request)  # missing or busy at start: CameraError, nothing to keep yet
        for warning in check_mode(self._capture, request):
            log.warning("%s", warning)
        self.reconnects = 0
        self._seq = 0
        super().__init__("v4l2-grab")

    def _capture_loop(self) -> None:
        failures = 0
        while not self._stop.is_set():
            if self._capture is None:
                self._reopen()
                continue
            ok, bgr = self._capture.read()
            host_ns = time.monotonic_ns()
            if not ok or bgr is None:
                failures += 1
                if failures >= FAILED_READS_BEFORE_REOPEN:
                    log.warning(f"{self.name} stopped delivering frames; reconnecting")
                    self._capture.release()
                    self._capture = None
                    failures = 0
                continue
            failures = 0
            stamp = capture_time_ns(self._capture.get(cv2.CAP_PROP_POS_MSEC), host_ns)
            self.slot.put(Frame(rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), timestamp_ns=stamp, seq=self._seq))
            self._seq += 1
        if self._capture is not None:
            self._capture.release()
        self.slot.finish()

    def _reopen(self) -> None:
        try:
            self._capture = self._opener(self.request)
        except CameraError:
            self._stop.wait(REOPEN_S)
            return
        self.reconnects += 1
        log.info(f"{self.name} is back (reconnect {self.reconnects})")

    def close(self) -> None:
        running = self._thread.is_alive()
        super().close()
        if not running and self._capture is not None:
            self._capture.release()
            self._capture = None
