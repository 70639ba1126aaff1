"""`vista-edge triton-repo`: configs Triton's own protobuf parses, the manifest's hashes carried over, and the
repository's Python model (BLS route) answering like the local frontend — run against a stand-in for Triton's
`triton_python_backend_utils` whose BLS calls run the repository's copied graphs on onnxruntime."""

from __future__ import annotations

import hashlib
import importlib
import json
import sys
from types import ModuleType, SimpleNamespace

import numpy as np
import onnxruntime as ort
import pytest
from conftest import TINY_MODEL
from google.protobuf import json_format

from runtime.cli import main
from runtime.onnx.frontend import OnnxFrontend
from runtime.triton import protocol as p
from runtime.triton.repository import RepositoryOptions, read_pbtxt, write_repository
from vista_edge.contract import read_manifest
from vista_edge.preprocess import normalize


def test_every_config_parses_and_matches_the_manifest(tmp_path):
    out = write_repository(TINY_MODEL, tmp_path / "repo", RepositoryOptions(tensorrt=True, graph_instances=2))
    manifest = read_manifest(TINY_MODEL)
    for role, entry in manifest.graphs.items():
        config = read_pbtxt(out / role / "config.pbtxt")
        assert config.backend == "onnxruntime" and config.max_batch_size == 0
        assert [(t.name, list(t.dims)) for t in config.input] == [(t.name, list(t.shape)) for t in entry.io.inputs]
        assert [(t.name, list(t.dims)) for t in config.output] == [(t.name, list(t.shape)) for t in entry.io.outputs]
        assert config.parameters["sha256"].string_value == entry.sha256
        assert hashlib.sha256((out / role / "1" / "model.onnx").read_bytes()).hexdigest() == entry.sha256
        assert (
            config.instance_group[0].count == 2 and config.instance_group[0].kind == config.instance_group[0].KIND_GPU
        )
        accelerator = config.optimization.execution_accelerators.gpu_execution_accelerator[0]
        assert accelerator.name == "tensorrt" and accelerator.parameters["precision_mode"] == "FP16"
    frontend = read_pbtxt(out / p.MODEL_NAME / "config.pbtxt")
    assert frontend.backend == "python" and frontend.max_batch_size == 8
    batcher = frontend.sequence_batching
    assert batcher.WhichOneof("strategy_choice") == "oldest" and batcher.oldest.max_candidate_sequences == 16
    assert batcher.control_input[0].name == p.ROBOT
    assert batcher.control_input[0].control[0].kind == batcher.control_input[0].control[0].CONTROL_SEQUENCE_CORRID
    files = sorted(f.name for f in (out / p.MODEL_NAME / "1").iterdir())
    assert files == ["manifest.json", "model.py", "protocol.py", "stateful.py"]


def test_without_batching_each_execution_gets_one_request_and_robots_still_share(tmp_path):
    out = write_repository(TINY_MODEL, tmp_path / "repo", RepositoryOptions(batching=False, gpu=False))
    frontend = read_pbtxt(out / p.MODEL_NAME / "config.pbtxt")
    oldest = frontend.sequence_batching.oldest
    assert frontend.max_batch_size == 1 and list(oldest.preferred_batch_size) == [1]
    assert oldest.max_queue_delay_microseconds == 0 and oldest.max_candidate_sequences == 16
    group = read_pbtxt(out / "encoder" / "config.pbtxt").instance_group[0]
    assert group.kind == group.KIND_CPU


def test_cli_writes_the_repository_and_refuses_a_full_folder(tmp_path, capsys):
    out = tmp_path / "repo"
    assert main(["triton-repo", str(TINY_MODEL), "-o", str(out), "--no-batching", "--version", "3"]) == 0
    assert (out / "decoder" / "3" / "model.onnx").is_file()
    assert "tritonserver --model-repository" in capsys.readouterr().out
    assert main(["triton-repo", str(TINY_MODEL), "-o", str(out)]) == 2
    assert main(["triton-repo", str(tmp_path / "none"), "-o", str(tmp_path / "other")]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert errors == [
        f"vista-edge: error: {out} is not empty: choose another -o folder or pass --overwrite",
        f"vista-edge: error: model folder {tmp_path / 'none'} does not exist; export one with vista-export "
        f"CHECKPOINT -o {tmp_path / 'none'}",
    ]


class FakeTensor:
    def __init__(self, name: str, array: np.ndarray) -> None:
        self.name, self.array = name, np.ascontiguousarray(array)

    @classmethod
    def from_dlpack(cls, name: str, capsule: object) -> FakeTensor:
        holder = SimpleNamespace(__dlpack__=lambda **_: capsule, __dlpack_device__=lambda: (1, 0))
        return cls(name, np.from_dlpack(holder).copy())

    def __dlpack__(self, **kwargs: object) -> object:
        return self.array.__dlpack__(**kwargs)

    def __dlpack_device__(self) -> tuple[int, int]:
        return (1, 0)


def fake_backend_utils(repository) -> ModuleType:
    """The parts of Triton's `triton_python_backend_utils` the model uses; BLS runs the repository's graphs."""
    sessions = {name: ort.InferenceSession(str(repository / name / "1" / "model.onnx")) for name in p_graphs()}
    module = ModuleType("triton_python_backend_utils")

    class InferenceRequest:
        def __init__(self, model_name: str, inputs: list, requested_output_names: list) -> None:
            self.model_name, self.inputs, self.names = model_name, inputs, requested_output_names

        def exec(self) -> SimpleNamespace:
            feeds = {t.name: t.array for t in self.inputs}
            values = sessions[self.model_name].run(self.names, feeds)
            return SimpleNamespace(has_error=lambda: False, outputs=dict(zip(self.names, values, strict=True)))

    module.Tensor = FakeTensor
    module.InferenceRequest = InferenceRequest
    module.InferenceResponse = lambda output_tensors, error=None: SimpleNamespace(tensors=output_tensors, error=error)
    module.TritonError = str
    module.get_input_tensor_by_name = lambda request, name: request.inputs.get(name)
    module.get_output_tensor_by_name = lambda response, name: FakeTensor(name, response.outputs[name])
    return module


def p_graphs() -> tuple[str, ...]:
    return ("encoder", "decoder", "point_head")


@pytest.fixture
def bls_model(tmp_path, monkeypatch):
    """The generated repository's model.py, initialised the way Triton does."""
    out = write_repository(TINY_MODEL, tmp_path / "repo", RepositoryOptions(gpu=False))
    monkeypatch.setitem(sys.modules, "triton_python_backend_utils", fake_backend_utils(out))
    for name in ("protocol", "stateful", "model"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.syspath_prepend(str(out / p.MODEL_NAME / "1"))
    module = importlib.import_module("model")
    config = json_format.MessageToDict(
        read_pbtxt(out / p.MODEL_NAME / "config.pbtxt"), preserving_proto_field_name=True
    )
    model = module.TritonPythonModel()
    model.initialize({"model_config": json.dumps(config)})
    yield module, model
    for name in ("protocol", "stateful", "model"):
        sys.modules.pop(name, None)


def request(robot: int, wire: str = "fp32", **inputs: np.ndarray) -> SimpleNamespace:
    tensors = {name: FakeTensor(name, value) for name, value in inputs.items()}
    tensors[p.ROBOT] = FakeTensor(p.ROBOT, np.array([[robot]], np.uint64))
    return SimpleNamespace(inputs=tensors, parameters=lambda: json.dumps({p.WIRE_PARAMETER: wire}))


def test_the_bls_model_answers_as_the_local_frontend(bls_model):
    module, model = bls_model
    local = OnnxFrontend(TINY_MODEL, providers="cpu")
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for _ in range(2)]
    assert np.array_equal(module.normalize(images[0]), normalize(images[0]))
    for view, image in enumerate(images):
        op, views = np.array([[p.OP_ENCODE]], np.int32), np.array([[view, -1]])
        (response,) = model.execute([request(7, OP=op, VIEWS=views, IMAGE=image[None])])
        tokens = response.tensors[0].array[0]
        assert np.abs(tokens - local.encode(image).tokens).max() <= 1e-6
    op, views = np.array([[p.OP_PAIR]], np.int32), np.array([[1, 0]])
    (response,) = model.execute([request(7, OP=op, VIEWS=views, MIN_CONF=np.array([[np.nan]]))])
    out = {t.name: t.array for t in response.tensors}
    expected = local.associate(local.encode(images[1]), local.encode(images[0]))
    assert out[p.POSE_CONF][0, 0] == pytest.approx(expected.conf_ij, abs=1e-6)
    assert np.abs(out[p.PTS3D][0, 0] - expected.pts3d_i).max() <= 1e-6
    assert np.abs(out[p.PTS_CONF][0, 1] - expected.conf_j).max() <= 1e-6
    (other,) = model.execute([request(8, OP=op, VIEWS=views)])  # another robot: nothing held
    assert {t.name: t.array for t in other.tensors}[p.MISSING].tolist() == [[1, 0]]


def test_a_request_without_a_robot_is_an_error_response(bls_model):
    _, model = bls_model
    bare = SimpleNamespace(inputs={p.OP: FakeTensor(p.OP, np.array([[0]], np.int32))}, parameters=lambda: "{}")
    (response,) = model.execute([bare])
    assert response.tensors == [] and "sequence_id" in response.error
