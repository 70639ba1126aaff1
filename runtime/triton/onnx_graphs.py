"""The graphs of an export folder on this process's onnxruntime, as the stateful frontend's `Graphs`.

`vista-edge serve` runs them in-process; they are `OnnxFrontend`'s own sessions (same providers,
I/O binding and hash check), so a pair computed on the server is the pair the robot would have
computed locally, bit for bit on the same provider.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from runtime.onnx.frontend import OnnxFrontend


class OnnxGraphs:
    """`OnnxFrontend` split at the graph boundaries the server needs (the SVD stays on the robot)."""

    def __init__(self, frontend: OnnxFrontend) -> None:
        self.frontend = frontend

    def encode(self, image_u8: np.ndarray) -> np.ndarray:
        return self.frontend.encode(image_u8).tokens

    def decode(self, tokens_i: np.ndarray, tokens_j: np.ndarray) -> Sequence[Any]:
        return self.frontend.decode(tokens_i, tokens_j)

    def points(self, tokens: np.ndarray, hidden: Any) -> tuple[np.ndarray, np.ndarray]:
        return self.frontend.points(tokens, hidden)
