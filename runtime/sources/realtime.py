"""Recorded input replayed like a live camera: paced at its own clock, dropping what is late.

`--realtime` is how live behaviour is tested without hardware. A reader thread decodes
each frame ahead of time, waits until its recorded instant (relative to the first frame,
divided by `speed`), stamps it with the host monotonic clock as a camera driver would,
and puts it in a one-frame slot. A consumer that is slower than the camera finds only
the newest frame there: the older one is dropped and counted, as with a V4L2 buffer of 1.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import replace

from runtime.sources.base import Frame, FrameSource
from vista_edge.errors import ConfigError


class LatestFrameSlot:
    """A one-frame mailbox between a capture thread and the frame loop; counts overwritten frames."""

    def __init__(self) -> None:
        self._frame: Frame | None = None
        self._closed = False
        self._error: BaseException | None = None
        self._cond = threading.Condition()
        self.delivered = 0
        self.dropped = 0

    def put(self, frame: Frame) -> None:
        with self._cond:
            if self._frame is not None:
                self.dropped += 1
            self._frame = frame
            self._cond.notify_all()

    def finish(self, error: BaseException | None = None) -> None:
        """No more frames (end of file, or a capture error to re-raise in the consumer)."""
        with self._cond:
            self._closed = True
            self._error = error
            self._cond.notify_all()

    def take(self, timeout_s: float | None = None) -> Frame | None:
        """The newest frame; None at the end (or after `timeout_s` without a frame)."""
        with self._cond:
            self._cond.wait_for(lambda: self._frame is not None or self._closed, timeout=timeout_s)
            frame, self._frame = self._frame, None
            if frame is None and self._error is not None:
                error, self._error = self._error, None
                raise error
            if frame is not None:
                self.delivered += 1
            return frame

    @property
    def closed(self) -> bool:
        with self._cond:
            return self._closed and self._frame is None

    def drain(self, stop: threading.Event) -> Iterator[Frame]:
        """Yield the newest frames until `stop` is set or the producer finished and the slot is empty."""
        while not stop.is_set():
            frame = self.take(timeout_s=0.5)
            if frame is not None:
                yield frame
            elif self.closed:
                return


class RealtimeSource:
    """Wraps a recorded `FrameSource`; iterate it like a live camera (see the module docstring)."""

    def __init__(self, inner: FrameSource, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ConfigError(f"--realtime-speed must be positive, got {speed}")
        self.inner = inner
        self.speed = speed
        self.name = f"{inner.name} (realtime x{speed:g})"
        self.slot = LatestFrameSlot()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _replay(self) -> None:
        error: BaseException | None = None
        try:
            start_host: int | None = None
            first_stamp = 0
            for frame in self.inner:
                if start_host is None:
                    start_host, first_stamp = time.monotonic_ns(), frame.timestamp_ns
                due = start_host + round((frame.timestamp_ns - first_stamp) / self.speed)
                while not self._stop.is_set() and (wait_ns := due - time.monotonic_ns()) > 0:
                    time.sleep(min(0.005, wait_ns * 1e-9))
                if self._stop.is_set():
                    break
                self.slot.put(replace(frame, timestamp_ns=time.monotonic_ns()))
        except BaseException as err:  # re-raised in the consumer's thread
            error = err
        finally:
            self.slot.finish(error)

    def __iter__(self) -> Iterator[Frame]:
        if self._thread is None:
            self._thread = threading.Thread(target=self._replay, name="realtime-replay", daemon=True)
            self._thread.start()
        yield from self.slot.drain(self._stop)

    @property
    def dropped(self) -> int:
        return self.slot.dropped

    def expected_frames(self) -> int | None:
        return None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.inner.close()
