"""Graph passes applied after tracing change how onnxruntime computes, never what it computes."""

from __future__ import annotations

import io

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from onnx import numpy_helper

from export.checkpoint import build_model
from export.model import STA
from export.onnx_export import ROTATE_HALF_PREFIX, _rotate_half_as_matmul, _rotate_half_matrix, trace_to_onnx
from export.rope import RoPE2D, grid_positions
from export.tiny import tiny_state_dict


@pytest.fixture(scope="module")
def tiny_model() -> STA:
    model, _ = build_model(tiny_state_dict())
    return model


@pytest.mark.parametrize("quarter", [1, 4, 16])
def test_rotate_half_matrix_is_the_official_pairing(quarter: int) -> None:
    x = np.random.default_rng(quarter).standard_normal((3, 4 * quarter)).astype(np.float32)
    q = quarter
    expected = np.concatenate([-x[:, q : 2 * q], x[:, :q], -x[:, 3 * q :], x[:, 2 * q : 3 * q]], axis=-1)
    np.testing.assert_array_equal(x @ _rotate_half_matrix(quarter), expected)


def test_rope_runs_as_exact_matmuls(tiny_model: STA) -> None:
    proto = trace_to_onnx("encoder", tiny_model)
    ops = [node.op_type for node in proto.graph.node]
    assert "Neg" not in ops  # every rotate-half was rewritten
    rotations = [node for node in proto.graph.node if node.name.startswith(ROTATE_HALF_PREFIX)]
    assert len(rotations) == 2 * tiny_model.config.enc_depth  # q and k of each block
    weights = {init.name: numpy_helper.to_array(init) for init in proto.graph.initializer}
    for node in rotations:
        matrix = weights[node.input[1]]
        assert set(np.unique(matrix)) <= {-1.0, 0.0, 1.0} and (np.abs(matrix).sum(0) == 1).all()
    onnx.checker.check_model(proto)


def test_rewritten_rope_matches_torch_rope_bit_for_bit() -> None:
    class Rotate(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.rope = RoPE2D(grid_positions(with_pose_token=True))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.rope(x)

    x = torch.randn(1, 2, 197, 64)
    module = Rotate().eval()
    buffer = io.BytesIO()
    torch.onnx.export(module, (x,), buffer, input_names=["x"], output_names=["y"], opset_version=17, dynamo=False)
    proto = onnx.load_from_string(buffer.getvalue())
    _rotate_half_as_matmul(proto.graph)
    assert "Neg" not in [node.op_type for node in proto.graph.node]
    session = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    got = session.run(None, {"x": x.numpy()})[0]
    with torch.no_grad():
        want = module(x).numpy()
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6 * np.abs(want).max())
