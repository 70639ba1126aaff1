"""Capture-to-send latency, measured per sent pose: what VISO_DELAY_MS / EKF2_EV_DELAY should be."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

MAX_SAMPLES = 100_000


@dataclass(frozen=True)
class LatencySummary:
    """Milliseconds from camera capture to the pose bytes leaving for the link."""

    count: int
    median_ms: float
    p99_ms: float
    max_ms: float

    def describe(self) -> str:
        if self.count == 0:
            return "no pose was sent"
        return (
            f"capture-to-send latency over {self.count} poses: median {self.median_ms:.1f} ms, "
            f"p99 {self.p99_ms:.1f} ms, max {self.max_ms:.1f} ms"
        )


class LatencyRecorder:
    """Thread-safe collector of (send - capture) delays; keeps the first MAX_SAMPLES."""

    def __init__(self) -> None:
        self._delays_ns: list[int] = []
        self._lock = threading.Lock()

    def record(self, capture_ns: int, send_ns: int) -> None:
        with self._lock:
            if len(self._delays_ns) < MAX_SAMPLES:
                self._delays_ns.append(send_ns - capture_ns)

    def summary(self) -> LatencySummary:
        with self._lock:
            delays = np.asarray(self._delays_ns, dtype=np.float64) * 1e-6
        if delays.size == 0:
            return LatencySummary(0, float("nan"), float("nan"), float("nan"))
        return LatencySummary(
            count=int(delays.size),
            median_ms=float(np.median(delays)),
            p99_ms=float(np.percentile(delays, 99)),
            max_ms=float(delays.max()),
        )
