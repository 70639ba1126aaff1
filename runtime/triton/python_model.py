"""The stateful frontend as a Triton Python-backend model (`model.py` of the generated repository).

Runs inside Triton's Python-backend stub, beside copies of `protocol.py` and `stateful.py`. The
graphs come from the config parameter `graphs`:
- `bls`: the repository's `encoder`, `decoder` and `point_head` onnxruntime models, called through
  Business Logic Scripting (so TensorRT and the graphs' instance groups apply) — a stock server;
- `vista-edge`: this environment's vista-edge `OnnxFrontend` on `model_dir` with `providers`
  (what `vista-edge serve` uses).
Tensors cross the stub by DLPack only: the stub's `as_numpy` / `Tensor(name, ndarray)` read
NumPy 2 arrays wrongly (they were built against NumPy 1), DLPack works with both.
"""

from __future__ import annotations

import ctypes
import json
import os
import sys
from typing import Any

# `vista-edge serve` names its environment's packages here: the stub's interpreter ignores PYTHONPATH
sys.path[:0] = [x for x in os.environ.get("VISTA_EDGE_SERVER_PATH", "").split(os.pathsep) if x]

import numpy as np  # noqa: E402
import triton_python_backend_utils as pb_utils  # noqa: E402

try:
    from . import protocol as p
    from .stateful import RequestError, StatefulFrontend
except ImportError:  # Triton loads model.py as a top-level module beside its copies
    import protocol as p  # type: ignore[no-redef]
    from stateful import RequestError, StatefulFrontend  # type: ignore[no-redef]


def as_numpy(tensor: Any) -> np.ndarray:
    return np.from_dlpack(tensor)


_set_capsule_name = ctypes.pythonapi.PyCapsule_SetName
_set_capsule_name.argtypes = [ctypes.py_object, ctypes.c_char_p]
_USED = ctypes.c_char_p(b"used_dltensor")  # kept alive here: a capsule keeps the pointer, not a copy


def as_tensor(name: str, array: np.ndarray) -> Any:
    """A Triton tensor taking over the array's memory (DLPack).

    The stub marks the capsule `used_dlpack`; NumPy's capsule deleter knows only `used_dltensor` and
    would print a ValueError for every tensor, so the capsule gets the name NumPy expects."""
    capsule = np.ascontiguousarray(array).__dlpack__()
    tensor = pb_utils.Tensor.from_dlpack(name, capsule)
    _set_capsule_name(capsule, _USED)
    return tensor


def normalize(image_u8: np.ndarray) -> np.ndarray:
    """(224, 224, 3) uint8 -> (1, 3, 224, 224) float32 in [-1, 1]; the same arithmetic as vista_edge.preprocess."""
    scaled = image_u8.astype(np.float32) / np.float32(255.0)
    return ((scaled - np.float32(0.5)) / np.float32(0.5)).transpose(2, 0, 1)[None].copy()


class BlsGraphs:
    """The graphs as the repository's onnxruntime models, through BLS."""

    DECODER_OUTPUTS = ("rot9_ij", "t_ij", "conf_ij", "hidden_ij", "rot9_ji", "t_ji", "conf_ji", "hidden_ji")

    def _run(self, model: str, inputs: dict[str, np.ndarray], outputs: tuple[str, ...]) -> list[np.ndarray]:
        request = pb_utils.InferenceRequest(
            model_name=model,
            inputs=[as_tensor(name, value) for name, value in inputs.items()],
            requested_output_names=list(outputs),
        )
        response = request.exec()
        if response.has_error():
            raise RequestError(f"{model}: {response.error().message()}")
        return [as_numpy(pb_utils.get_output_tensor_by_name(response, name)) for name in outputs]

    def encode(self, image_u8: np.ndarray) -> np.ndarray:
        return self._run("encoder", {"image": normalize(image_u8)}, ("tokens",))[0]

    def decode(self, tokens_i: np.ndarray, tokens_j: np.ndarray) -> list[np.ndarray]:
        return self._run("decoder", {"tokens_i": tokens_i, "tokens_j": tokens_j}, self.DECODER_OUTPUTS)

    def points(self, tokens: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts3d, conf = self._run("point_head", {"tokens": tokens, "hidden": hidden}, ("pts3d", "conf"))
        return pts3d, conf


def vista_edge_graphs(model_dir: str, providers: str) -> Any:
    from runtime.onnx.frontend import OnnxFrontend
    from runtime.triton.onnx_graphs import OnnxGraphs

    return OnnxGraphs(OnnxFrontend(model_dir, providers=providers or None))


class TritonPythonModel:
    """Triton's entry points: `initialize` builds the graphs and the caches, `execute` answers a batch."""

    def initialize(self, args: dict[str, str]) -> None:
        config = json.loads(args["model_config"])
        parameters = {key: value.get("string_value", "") for key, value in config.get("parameters", {}).items()}
        if parameters.get("graphs", "bls") == "vista-edge":
            graphs = vista_edge_graphs(parameters["model_dir"], parameters.get("providers", ""))
        else:
            graphs = BlsGraphs()
        views = int(parameters.get("views_per_robot", "64"))
        idle_s = float(config["sequence_batching"]["max_sequence_idle_microseconds"]) / 1e6
        self.frontend = StatefulFrontend(graphs, views_per_robot=views, idle_s=idle_s)

    def execute(self, requests: list[Any]) -> list[Any]:
        return [self._answer(request) for request in requests]

    def _answer(self, request: Any) -> Any:
        try:
            inputs = {}
            for name in (p.OP, p.VIEWS, p.IMAGE, p.TOKENS_IN, p.MIN_CONF, p.ROBOT):
                tensor = pb_utils.get_input_tensor_by_name(request, name)
                if tensor is not None:
                    inputs[name] = as_numpy(tensor)
            if p.ROBOT not in inputs:
                raise RequestError("no ROBOT correlation id: send each request with sequence_id = the robot's id")
            robot = str(int(inputs.pop(p.ROBOT).reshape(-1)[0]))
            wire = str(json.loads(request.parameters() or "{}").get(p.WIRE_PARAMETER, "fp32"))
            outputs = self.frontend.handle(robot, inputs, wire)
        except RequestError as err:
            return pb_utils.InferenceResponse(output_tensors=[], error=pb_utils.TritonError(str(err)))
        return pb_utils.InferenceResponse(output_tensors=[as_tensor(name, value) for name, value in outputs.items()])
