"""The frontend of a run with `--frontend triton://…`: the server first, the local model through outages.

A call the server does not answer in time starts an outage (one warning line). With `--model`
also given, the run goes on on the local model (the views encoded meanwhile get their ids, and
their tokens go up when the server is back); without one, the keyframe work waits and tries the
server again every `retry` seconds — in a live run the frame loop keeps tracking meanwhile, with
its honest quality. A call after `retry` seconds tries the server again on a fresh channel; when
it answers, the outage ends (one line). Nothing is lost either way: every keyframe and pair is
computed, by the server or locally. `remote_summary()` goes into `summary.json`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from runtime.triton.address import TritonAddress, parse_address
from runtime.triton.client import RemoteView, TritonFrontend, UnreachableError
from vista_edge.errors import ConfigError, RemoteError
from vista_edge.frontend import EncodedView, PairResult
from vista_edge.stop import stop_signals

log = logging.getLogger("vista_edge.remote")
T = TypeVar("T")


class ResilientFrontend:
    """`remote` while it answers, `local` (or waiting) while it does not; counts the outages."""

    def __init__(
        self,
        remote: TritonFrontend,
        local: Any = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        stopping: Callable[[], bool] = lambda: stop_signals().requested,
    ) -> None:
        self.remote = remote
        self.local = local
        self._clock, self._sleep, self._stopping = clock, sleep, stopping
        self._down_since: float | None = None
        self._next_try = 0.0
        self.outages: list[float] = []  # seconds of each ended outage
        self.local_calls = 0
        self.keyframes = 0

    @property
    def address(self) -> TritonAddress:
        return self.remote.address

    def start_down(self, reason: str) -> None:
        """Begin in an outage (the server was unreachable at start and a local model is there)."""
        self._outage(reason)

    def encode(self, image_rgb_u8: np.ndarray) -> RemoteView:
        self.keyframes += 1
        view_id = self.remote.new_view_id()
        return self._call(
            lambda: self.remote.encode(image_rgb_u8, view_id),
            lambda: RemoteView(tokens=self.local.encode(image_rgb_u8).tokens, view_id=view_id),
        )

    def associate(self, view_i: EncodedView, view_j: EncodedView, *, min_pose_conf: float | None = None) -> PairResult:
        return self._call(
            lambda: self.remote.associate(view_i, view_j, min_pose_conf=min_pose_conf),
            lambda: self.local.associate(view_i, view_j, min_pose_conf=min_pose_conf),
        )

    def _call(self, remote: Callable[[], T], local: Callable[[], T]) -> T:
        while True:
            if self._down_since is None or self._clock() >= self._next_try:
                try:
                    result = remote()
                except UnreachableError as err:
                    self._outage(str(err))
                else:
                    self._back()
                    return result
            if self.local is not None:
                self.local_calls += 1
                return local()
            if self._stopping():
                raise RemoteError(
                    f"stopped while keyframe work waited for the Triton server {self.address} to come back: what "
                    "was already written is kept (a live run's poses and live_summary.json), the map is not; add "
                    "--model DIR to fall back on a local model during outages"
                )
            self._sleep(max(0.05, self._next_try - self._clock()))

    def _outage(self, reason: str) -> None:
        now = self._clock()
        if self._down_since is None:
            self._down_since = now
            then = "the local model runs until it is back" if self.local is not None else "keyframe work waits for it"
            log.warning("Triton server unreachable (%s): %s", reason, then)
        self._next_try = now + self.address.retry_s
        self.remote.reconnect()

    def _back(self) -> None:
        if self._down_since is not None:
            seconds = self._clock() - self._down_since
            self.outages.append(seconds)
            self._down_since = None
            log.info("Triton server %s is back after %.1f s", self.address, seconds)

    def remote_summary(self) -> dict:
        """Remote latency, bytes per keyframe and outages, for summary.json."""
        stats = self.remote.stats
        latency = np.asarray(stats.latency_s) * 1e3
        outages = [*self.outages]
        if self._down_since is not None:
            outages.append(self._clock() - self._down_since)
        keyframes = self.keyframes or None
        return {
            "server": str(self.address),
            "wire": self.address.wire,
            "calls": stats.calls,
            "latency_ms_median": float(np.median(latency)) if latency.size else None,
            "latency_ms_p99": float(np.percentile(latency, 99)) if latency.size else None,
            "bytes_up": stats.bytes_up,
            "bytes_down": stats.bytes_down,
            "bytes_up_per_keyframe": stats.bytes_up / keyframes if keyframes else None,
            "bytes_down_per_keyframe": stats.bytes_down / keyframes if keyframes else None,
            "calls_by_operation": {
                op: {"calls": c, "bytes_up": u, "bytes_down": d} for op, (c, u, d) in stats.by_op.items()
            },
            "outages": len(outages),
            "outage_seconds": float(sum(outages)),
            "local_calls": self.local_calls,
            "still_down_at_end": self._down_since is not None,
        }


def open_remote(address_text: str, model: str | None, threads: int | None = None, providers: Any = None) -> Any:
    """The frontend for `--frontend triton://…` (and `--model` as the fallback); one line if unusable at start."""
    address = parse_address(address_text)
    try:
        remote = TritonFrontend(address)
    except ImportError:
        raise ConfigError("--frontend triton:// needs tritonclient: pip install -e '.[triton]'") from None
    local = None
    if model is not None:
        from runtime.onnx.frontend import OnnxFrontend

        local = OnnxFrontend(model, providers=providers, threads=threads)
    frontend = ResilientFrontend(remote, local)
    try:
        remote.check()
    except UnreachableError as err:
        if local is None:
            raise RemoteError(
                f"cannot reach the Triton server ({err}): start one with `vista-edge serve MODEL_DIR --port "
                f"{address.port}`, fix --frontend, or add --model DIR to fall back on a local model"
            ) from None
        frontend.start_down(str(err))
    return frontend
