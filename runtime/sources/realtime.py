"""Recorded input replayed like a live camera: paced at its own clock, dropping what is late.

`--realtime` is how live behaviour is tested without hardware. A reader thread decodes
each frame ahead of time, waits until its recorded instant (relative to the first frame,
divided by `speed`), stamps it with the host monotonic clock as a camera driver would,
and puts it in a one-frame slot. A consumer that is slower than the camera finds only
the newest frame there: the older one is dropped and counted, as with a V4L2 buffer of 1.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

from runtime.sources.base import FrameSource
from runtime.sources.capture_thread import CaptureThreadSource
from vista_edge.errors import ConfigError


class RealtimeSource(CaptureThreadSource):
    """Wraps a recorded `FrameSource`; iterate it like a live camera (see the module docstring).

    `clock` (monotonic nanoseconds) and `sleep` (seconds) are the host's; tests pass a simulated pair.
    """

    def __init__(
        self,
        inner: FrameSource,
        speed: float = 1.0,
        *,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not speed > 0:
            raise ConfigError(f"--realtime-speed must be positive, got {speed}")
        self.inner = inner
        self.speed = speed
        self._clock = clock
        self._sleep = sleep
        self.name = f"{inner.name} (realtime x{speed:g})"
        super().__init__("realtime-replay")

    def _capture_loop(self) -> None:
        error: BaseException | None = None
        try:
            start_host: int | None = None
            first_stamp = 0
            for frame in self.inner:
                if start_host is None:
                    start_host, first_stamp = self._clock(), frame.timestamp_ns
                due = start_host + round((frame.timestamp_ns - first_stamp) / self.speed)
                while not self._stop.is_set() and (wait_ns := due - self._clock()) > 0:
                    self._sleep(min(0.005, wait_ns * 1e-9))
                if self._stop.is_set():
                    break
                self.slot.put(replace(frame, timestamp_ns=self._clock(), source_ns=frame.timestamp_ns))
        except BaseException as err:  # re-raised in the consumer's thread
            error = err
        finally:
            self.slot.finish(error)

    @property
    def bad_frames(self) -> int:
        """Bad frames the recording skipped (`runtime.sources.recorded`)."""
        return getattr(self.inner, "bad_frames", 0)

    def bad_files(self) -> list[str]:
        return self.inner.bad_files() if hasattr(self.inner, "bad_files") else []

    @property
    def failure(self) -> str | None:
        """Why the recording ended early (too many bad frames), else None."""
        return getattr(self.inner, "failure", None)

    def close(self) -> None:
        super().close()
        self.inner.close()
