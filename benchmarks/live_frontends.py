"""Frontends for the live benchmark and tests: the scenes oracle, answering only after a network's cost.

An oracle that answers at once is not the network. `CostedFrontend` wraps any frontend and
holds each answer back for the time the real export takes on this CPU — encoder per view,
decoder per pair, point head per view when the pointmaps are computed — burning a core the
whole time (hashing a buffer, which releases the GIL as onnxruntime does), so the frame loop
feels the same CPU load as with the real model. Use it with `--frontend-factory` or
`run_live(..., frontend_factory=functools.partial(costed_oracle, folder, cost))`.
"""

from __future__ import annotations

import hashlib
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
_BUFFER = bytes(1 << 18)  # 256 kB: ~0.3 ms of hashing per update, GIL released


@dataclass(frozen=True)
class NetworkCost:
    """Seconds per call of one export on this CPU (from `benchmarks/frontend.py`)."""

    name: str
    encoder_s: float
    decoder_s: float
    point_head_s: float  # per view; an accepted pass runs it for both views


# Full-size exports, best of 7 with 2 threads (docs/benchmarks.md, Frontend).
FULL_FP32 = NetworkCost("full-size fp32", 0.558, 0.436, 0.162)
FULL_INT8 = NetworkCost("full-size int8", 0.153, 0.165, 0.129)
FREE = NetworkCost("no cost (oracle at once)", 0.0, 0.0, 0.0)


def burn(seconds: float) -> None:
    """Keep one core busy for `seconds` without holding the GIL."""
    end = time.perf_counter() + seconds
    digest = hashlib.blake2b()
    while time.perf_counter() < end:
        digest.update(_BUFFER)


class CostedFrontend:
    """`inner`'s answers, each released after `cost` (see the module docstring)."""

    def __init__(self, inner: Any, cost: NetworkCost) -> None:
        self.inner = inner
        self.cost = cost

    def encode(self, image_rgb_u8: Any) -> Any:
        burn(self.cost.encoder_s)
        return self.inner.encode(image_rgb_u8)

    def associate(self, view_i: Any, view_j: Any, *, min_pose_conf: float | None = None) -> Any:
        burn(self.cost.decoder_s)
        pair = self.inner.associate(view_i, view_j, min_pose_conf=min_pose_conf)
        if pair.has_points:
            burn(2 * self.cost.point_head_s)
        return pair


def costed_oracle(folder: str, cost: NetworkCost) -> CostedFrontend:
    """The scenes oracle on the rendered sequence `folder`, at `cost` per call (a frontend factory)."""
    tests = str(REPO / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    from oracle_frontend import OracleAdapter

    return CostedFrontend(OracleAdapter(Path(folder)), cost)


def measure_cost(model_dir: Path, name: str, repeats: int = 5) -> NetworkCost:
    """Best-of-`repeats` per-call times of a real export with the keyframe process's thread count."""
    import numpy as np

    from runtime.keyframes.job import keyframe_threads
    from runtime.onnx.frontend import OnnxFrontend

    frontend = OnnxFrontend(model_dir, threads=keyframe_threads(), check_hashes=False)
    image = np.random.default_rng(0).integers(0, 255, (224, 224, 3), dtype=np.uint8)
    encode, decode, full = [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        view = frontend.encode(image)
        encode.append(time.perf_counter() - start)
        start = time.perf_counter()
        frontend.associate(view, view, min_pose_conf=2.0)  # point head skipped
        decode.append(time.perf_counter() - start)
        start = time.perf_counter()
        frontend.associate(view, view)
        full.append(time.perf_counter() - start)
    point_head = max(0.0, (min(full) - min(decode)) / 2)
    return NetworkCost(name, min(encode), min(decode), point_head)
