"""OnnxFrontend and its sessions: typed errors for broken folders and bad input, provider handling."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_MODEL

from runtime.frontend import OnnxFrontend
from runtime.sessions import CPU, resolve_providers
from vista_edge.contract import MANIFEST_NAME, sha256_file
from vista_edge.errors import InputError, ModelError
from vista_edge.frontend import EncodedView


@pytest.fixture()
def model_copy(tmp_path: Path) -> Path:
    return Path(shutil.copytree(TINY_MODEL, tmp_path / "model"))


@pytest.fixture(scope="module")
def frontend() -> OnnxFrontend:
    return OnnxFrontend(TINY_MODEL, providers=["CPUExecutionProvider"])


def _edit_manifest(folder: Path, edit) -> None:
    path = folder / MANIFEST_NAME
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_pair_result_types(frontend: OnnxFrontend) -> None:
    rng = np.random.default_rng(1)
    view_i = frontend.encode(rng.integers(0, 256, (224, 224, 3), dtype=np.uint8))
    view_j = frontend.encode(rng.integers(0, 256, (224, 224, 3), dtype=np.uint8))
    assert view_i.tokens.shape == (1, 196, 64) and view_i.tokens.dtype == np.float32
    pair = frontend.associate(view_i, view_j)
    assert pair.pose_ij.shape == (4, 4) and pair.pose_ij.dtype == np.float64
    np.testing.assert_allclose(pair.pose_ji[:3, :3] @ pair.pose_ji[:3, :3].T, np.eye(3), atol=1e-12)
    assert isinstance(pair.conf_ij, float) and 0.0 < pair.conf_ij < 1.0
    assert pair.pts3d_i.shape == (224, 224, 3) and pair.conf_j.shape == (224, 224)
    assert (pair.conf_i >= 1.0).all()
    swapped = frontend.associate(view_j, view_i)
    np.testing.assert_allclose(swapped.pose_ij, pair.pose_ji, atol=1e-5)  # one shared stack, symmetric streams


def test_bad_inputs_are_input_errors(frontend: OnnxFrontend) -> None:
    with pytest.raises(InputError, match="uint8 RGB view"):
        frontend.encode(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(InputError, match="uint8 RGB view"):
        frontend.encode(np.zeros((224, 224, 3), np.float32))
    good = frontend.encode(np.zeros((224, 224, 3), np.uint8))
    with pytest.raises(InputError, match="view_j does not hold this model's tokens"):
        frontend.associate(good, EncodedView(np.zeros((1, 196, 128), np.float32)))


def test_missing_folder_and_graph(tmp_path: Path, model_copy: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        OnnxFrontend(tmp_path / "absent")
    (model_copy / "decoder.onnx").unlink()
    with pytest.raises(ModelError, match=r"decoder\.onnx is missing"):
        OnnxFrontend(model_copy)


def test_corrupt_graph(model_copy: Path) -> None:
    (model_copy / "point_head.onnx").write_bytes(b"\x00garbage" * 100)
    with pytest.raises(ModelError, match="does not match the sha256"):
        OnnxFrontend(model_copy)
    with pytest.raises(ModelError, match="onnxruntime cannot load"):
        OnnxFrontend(model_copy, check_hashes=False)


def test_graph_that_does_not_match_the_manifest(model_copy: Path) -> None:
    shutil.copy(model_copy / "decoder.onnx", model_copy / "encoder.onnx")
    digest = sha256_file(model_copy / "encoder.onnx")
    _edit_manifest(model_copy, lambda data: data["graphs"]["encoder"].update(sha256=digest))
    with pytest.raises(ModelError, match=r"encoder\.onnx inputs .* do not match the manifest"):
        OnnxFrontend(model_copy)


def test_provider_resolution(caplog: pytest.LogCaptureFixture) -> None:
    assert resolve_providers(["cpu"]) == [CPU]
    assert resolve_providers(None)[-1] == CPU
    with pytest.raises(ModelError, match="unknown execution provider 'gpu'"):
        resolve_providers(["gpu"])
    import onnxruntime as ort

    if "CUDAExecutionProvider" not in ort.get_available_providers():
        with caplog.at_level(logging.WARNING):
            assert resolve_providers(["cuda", "cpu"]) == [CPU]
        assert "CUDAExecutionProvider is not available" in caplog.text
