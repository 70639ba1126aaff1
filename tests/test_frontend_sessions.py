"""OnnxFrontend and its sessions: typed errors for broken folders and bad input, providers, I/O binding."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
from conftest import TINY_MODEL

from runtime.onnx import start_failures
from runtime.onnx.frontend import OnnxFrontend
from runtime.onnx.providers import ProviderPlan, engine_cache_root
from runtime.onnx.sessions import CPU, plan_providers, report_providers, resolve_providers
from vista_edge.contract import MANIFEST_NAME, sha256_file
from vista_edge.errors import ConfigError, InputError, ModelError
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
    with pytest.raises(ConfigError, match="unknown execution provider 'gpu'"):
        resolve_providers(["gpu"])
    if "CUDAExecutionProvider" not in ort.get_available_providers():
        with caplog.at_level(logging.WARNING):
            assert resolve_providers(["cuda", "cpu"]) == [CPU]
        assert "cuda skipped: not in this onnxruntime build" in caplog.text and "'.[gpu]'" in caplog.text


@pytest.mark.skipif("TensorrtExecutionProvider" in ort.get_available_providers(), reason="needs a build without it")
def test_unavailable_provider_is_skipped_with_its_reason_and_cpu_runs(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="vista_edge.providers"):
        frontend = OnnxFrontend(TINY_MODEL, providers="tensorrt,cpu", provider_options=["tensorrt.fp16=false"])
    assert frontend.providers == [CPU]
    assert frontend.used_providers == {role: [CPU] for role in ("encoder", "decoder", "point_head")}
    assert any("tensorrt skipped: not in this onnxruntime build" in line for line in frontend.provider_warnings)
    assert "tensorrt skipped" in caplog.text and "providers: encoder, decoder, point_head run on cpu" in caplog.text


def test_cpu_options_reach_the_sessions() -> None:
    frontend = OnnxFrontend(TINY_MODEL, providers="cpu", provider_options=["cpu.threads=1", "cpu.spinning=false"])
    options = frontend._sessions["decoder"].get_session_options()
    assert options.intra_op_num_threads == 1
    assert options.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert (
        OnnxFrontend(TINY_MODEL, providers="cpu", threads=2)
        ._sessions["encoder"]
        .get_session_options()
        .intra_op_num_threads
        == 2
    )


def test_a_provider_that_does_not_start_is_named(caplog: pytest.LogCaptureFixture) -> None:
    plan = ProviderPlan((("CUDAExecutionProvider", {}), (CPU, {})), {})
    with caplog.at_level(logging.INFO, logger="vista_edge.providers"):
        warnings = report_providers(plan, {"encoder": [CPU], "decoder": ["CUDAExecutionProvider", CPU]})
    # this CPU build has no CUDA provider library: the cause says so, with the fix, on one line
    assert warnings == [
        "cuda skipped for encoder: libonnxruntime_providers_cuda.so missing: onnxruntime is not the GPU build: "
        "pip install -e '.[gpu]'"
    ]
    assert "providers: encoder on cpu, decoder on cuda" in caplog.text


def test_engine_cache_folders_are_created_per_model(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ort, "get_available_providers", lambda: ["TensorrtExecutionProvider", CPU])
    plan = plan_providers("tensorrt", tmp_path / "engines" / "abc")
    assert plan.cache_dirs == (tmp_path / "engines" / "abc" / "tensorrt",) and plan.cache_dirs[0].is_dir()
    (tmp_path / "file").write_text("")
    with pytest.raises(ModelError, match=r"cannot create the engine cache folder .* tensorrt\.cache_dir=DIR"):
        plan_providers("tensorrt", tmp_path / "file" / "abc")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert engine_cache_root() == tmp_path / "xdg" / "vista-edge" / "engines"


def test_io_binding_matches_plain_runs_bit_for_bit(frontend: OnnxFrontend) -> None:
    plain = OnnxFrontend(TINY_MODEL, providers="cpu", io_binding=False)
    rng = np.random.default_rng(7)
    view_i = frontend.encode(rng.integers(0, 256, (224, 224, 3), dtype=np.uint8))
    view_j = frontend.encode(rng.integers(0, 256, (224, 224, 3), dtype=np.uint8))
    bound, reference = frontend.associate(view_i, view_j), plain.associate(view_i, view_j)
    for name in ("pose_ij", "pose_ji", "pts3d_i", "conf_i", "pts3d_j", "conf_j"):
        np.testing.assert_array_equal(getattr(bound, name), getattr(reference, name))
    assert (bound.conf_ij, bound.conf_ji) == (reference.conf_ij, reference.conf_ji)
    assert frontend.hidden_device == ("cpu", 0)
    outputs = frontend._decode_bound({"tokens_i": view_i.tokens, "tokens_j": view_j.tokens})
    hidden = outputs[3]
    assert isinstance(hidden, ort.OrtValue) and hidden.device_name() == "cpu"  # never copied into NumPy
    assert isinstance(outputs[0], np.ndarray)


def test_a_provider_that_raises_at_start_falls_back_to_cpu(monkeypatch: pytest.MonkeyPatch, caplog) -> None:
    real = ort.InferenceSession

    def session(path, sess_options=None, providers=None):
        if any((p if isinstance(p, str) else p[0]) != CPU for p in providers):
            raise RuntimeError("Failed to load library libonnxruntime_providers_cuda.so\nmore lines")
        return real(path, sess_options=sess_options, providers=providers)

    monkeypatch.setattr(ort, "get_available_providers", lambda: ["CUDAExecutionProvider", CPU])
    monkeypatch.setattr(ort, "InferenceSession", session)
    monkeypatch.setattr(start_failures, "_ERRORS", {})
    with caplog.at_level(logging.WARNING, logger="vista_edge.providers"):
        frontend = OnnxFrontend(TINY_MODEL, providers="cuda,cpu")
    assert frontend.used_providers["decoder"] == [CPU]
    # onnxruntime's raw text is kept as the cause's input, and the log has the one cause line only
    assert start_failures._ERRORS["CUDAExecutionProvider"].startswith("Failed to load library libonnxruntime_providers")
    assert len(frontend.provider_warnings) == 1 and caplog.text.count("cuda skipped") == 1
    assert frontend.provider_warnings[0].startswith("cuda skipped for encoder, decoder, point_head: ")
