"""The stateful frontend on the server: per-robot token caches and the requests of `protocol`.

Self-contained (NumPy and `protocol` only): a generated model repository carries a copy beside
its Python model, and `vista-edge serve` uses it in-process. The graphs come from a `Graphs`
object (onnxruntime sessions, or BLS calls into the repository's onnxruntime models), so the
cache logic is one piece of code for both server routes.

Invariant: a robot's cache only ever holds tokens that robot sent or had encoded, at most
`views_per_robot` of them, least recently used first out; a robot silent for `idle_s` is dropped.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

try:
    from . import protocol as p
except ImportError:  # the copy inside a model repository is a top-level module
    import protocol as p  # type: ignore[no-redef]


class Graphs(Protocol):
    """The three graphs of an export folder, batch 1."""

    def encode(self, image_u8: np.ndarray) -> np.ndarray:
        """(224, 224, 3) uint8 RGB -> (1, 196, C) float32 tokens."""
        ...

    def decode(self, tokens_i: np.ndarray, tokens_j: np.ndarray) -> Sequence[Any]:
        """rot9_ij, t_ij, conf_ij, hidden_ij, rot9_ji, t_ji, conf_ji, hidden_ji (the manifest's order)."""
        ...

    def points(self, tokens: np.ndarray, hidden: Any) -> tuple[np.ndarray, np.ndarray]:
        """One stream's point head: (224, 224, 3) pts3d, (224, 224) conf."""
        ...


class RequestError(ValueError):
    """A request that does not follow `protocol` (the server answers it with this message)."""


class StatefulFrontend:
    """Handle robots' requests against `graphs`, keeping each robot's tokens by view id."""

    def __init__(
        self,
        graphs: Graphs,
        views_per_robot: int = 64,
        idle_s: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.graphs = graphs
        self.views_per_robot = views_per_robot
        self.idle_s = idle_s
        self._clock = clock
        self._caches: dict[str, OrderedDict[int, np.ndarray]] = {}
        self._seen: dict[str, float] = {}
        self._lock = threading.Lock()

    def held(self, robot: str) -> list[int]:
        """The view ids this robot's cache holds, oldest use first."""
        with self._lock:
            return list(self._caches.get(robot, {}))

    def handle(self, robot: str, inputs: Mapping[str, np.ndarray], wire: str = "fp32") -> dict[str, np.ndarray]:
        """One request of `robot` -> its outputs (named for the wire)."""
        if wire not in p.WIRE_DTYPES:
            raise RequestError(f"unknown wire precision {wire!r}: use fp32 or fp16")
        op = int(_field(inputs, p.OP).reshape(-1)[0])
        views = _field(inputs, p.VIEWS).reshape(-1)
        with self._lock:
            cache = self._cache(robot)
        if op == p.OP_ENCODE:
            tokens = self.graphs.encode(_field(inputs, p.IMAGE).reshape(224, 224, 3))
            self._store(robot, cache, int(views[0]), tokens)
            return {p.wire_name(p.TOKENS, wire): _wire(tokens[None], wire)}
        if op == p.OP_PUT:
            tokens = np.ascontiguousarray(_field(inputs, p.TOKENS_IN)[0], dtype=np.float32)
            self._store(robot, cache, int(views[0]), tokens)
            return {p.MISSING: np.full((1, 2), -1, np.int64)}
        if op == p.OP_END:
            with self._lock:
                self._caches.pop(robot, None)
                self._seen.pop(robot, None)
            return {p.MISSING: np.full((1, 2), -1, np.int64)}
        if op == p.OP_PAIR:
            return self._pair(robot, cache, int(views[0]), int(views[1]), inputs.get(p.MIN_CONF), wire)
        raise RequestError(f"unknown operation {op}: expected {p.OP_ENCODE}, {p.OP_PAIR}, {p.OP_PUT} or {p.OP_END}")

    def _cache(self, robot: str) -> OrderedDict[int, np.ndarray]:
        """This robot's cache; robots silent for longer than `idle_s` are dropped first. Holds the lock."""
        now = self._clock()
        for other in [r for r, seen in self._seen.items() if now - seen > self.idle_s and r != robot]:
            del self._caches[other], self._seen[other]
        self._seen[robot] = now
        return self._caches.setdefault(robot, OrderedDict())

    def _store(self, robot: str, cache: OrderedDict[int, np.ndarray], view: int, tokens: np.ndarray) -> None:
        with self._lock:
            cache[view] = tokens
            cache.move_to_end(view)
            while len(cache) > self.views_per_robot:
                cache.popitem(last=False)

    def _pair(self, robot: str, cache: OrderedDict, i: int, j: int, min_conf: Any, wire: str) -> dict[str, np.ndarray]:
        """Poses and confidences of (i, j), pointmaps unless skipped; only `MISSING` when a view is not held."""
        with self._lock:
            for v in (i, j):
                if v in cache:
                    cache.move_to_end(v)
            tokens_i, tokens_j = cache.get(i), cache.get(j)
        missing = np.asarray([[-1 if tokens is not None else v for v, tokens in ((i, tokens_i), (j, tokens_j))]])
        if tokens_i is None or tokens_j is None:
            return {p.MISSING: missing}
        rot9_ij, t_ij, conf_ij, hidden_ij, rot9_ji, t_ji, conf_ji, hidden_ji = self.graphs.decode(tokens_i, tokens_j)
        raw = [np.concatenate([np.reshape(r, 9), np.reshape(t, 3)]) for r, t in ((rot9_ij, t_ij), (rot9_ji, t_ji))]
        confs = np.asarray([[np.reshape(conf_ij, -1)[0], np.reshape(conf_ji, -1)[0]]], np.float32)
        outputs = {p.POSE_RAW: np.stack(raw).astype(np.float32)[None], p.POSE_CONF: confs, p.MISSING: missing}
        threshold = float(np.reshape(min_conf, -1)[0]) if min_conf is not None else float("nan")
        if threshold == threshold and float(confs[0, 0]) < threshold:  # NaN: never skipped
            return outputs  # the point head skipped: no pointmaps on the wire
        pts_i, conf_i = self.graphs.points(tokens_i, hidden_ij)
        pts_j, conf_j = self.graphs.points(tokens_j, hidden_ji)
        outputs[p.wire_name(p.PTS3D, wire)] = _wire(np.stack([pts_i, pts_j])[None], wire)
        outputs[p.wire_name(p.PTS_CONF, wire)] = _wire(np.stack([conf_i, conf_j])[None], wire)
        return outputs


def _field(inputs: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    if name not in inputs or inputs[name] is None:
        raise RequestError(f"request has no {name} input")
    return np.asarray(inputs[name])


def _wire(array: np.ndarray, wire: str) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=p.WIRE_DTYPES[wire])
