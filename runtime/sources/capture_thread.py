"""Sources fed by a capture thread: a one-frame mailbox and the thread's lifecycle.

A live camera must hand the frame loop the newest frame, never a queue of stale ones; the
capture thread overwrites the slot and counts what it overwrote, as a V4L2 buffer of 1 does.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator

from runtime.sources.base import Frame


class LatestFrameSlot:
    """A one-frame mailbox between a capture thread and the frame loop; counts overwritten frames."""

    def __init__(self) -> None:
        self._frame: Frame | None = None
        self._closed = False
        self._error: BaseException | None = None
        self._cond = threading.Condition()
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


class CaptureThreadSource:
    """Base of sources whose frames come from `_capture_loop` running in a daemon thread.

    The loop puts frames into `self.slot` until `self._stop` is set, then calls
    `self.slot.finish(error)`. Iterating starts the thread once and yields the newest frames.
    """

    join_timeout_s = 2.0

    def __init__(self, thread_name: str) -> None:
        self.slot = LatestFrameSlot()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._capture_loop, name=thread_name, daemon=True)

    def _capture_loop(self) -> None:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        if self._thread.ident is None and not self._stop.is_set():
            self._thread.start()
        yield from self.slot.drain(self._stop)

    @property
    def dropped(self) -> int:
        return self.slot.dropped

    def expected_frames(self) -> int | None:
        return None

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=self.join_timeout_s)
