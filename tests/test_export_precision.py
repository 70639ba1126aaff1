"""Reduced-precision graphs keep the contract (fp32 I/O) and the numerically touchy ops in fp32."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto

from export.checkpoint import build_model
from export.model import STA
from export.onnx_export import ROTATE_HALF_PREFIX, trace_to_onnx
from export.pipeline import point_head_calibration
from export.precision import FP32_CONV_SCOPE, FP32_OPS, convert
from export.tiny import tiny_state_dict


@pytest.fixture(scope="module")
def tiny_model() -> STA:
    model, _ = build_model(tiny_state_dict())
    return model


@pytest.fixture(scope="module")
def decoder_fp32(tiny_model: STA) -> onnx.ModelProto:
    return trace_to_onnx("decoder", tiny_model)


def _types(proto: onnx.ModelProto) -> dict[str, int]:
    inferred = onnx.shape_inference.infer_shapes(proto)
    graph = inferred.graph
    types = {v.name: v.type.tensor_type.elem_type for v in [*graph.value_info, *graph.input, *graph.output]}
    types.update({init.name: init.data_type for init in graph.initializer})
    return types


def test_fp16_keeps_io_and_sensitive_ops_in_fp32(decoder_fp32: onnx.ModelProto) -> None:
    proto = convert(decoder_fp32, "fp16")
    graph = proto.graph
    assert all(v.type.tensor_type.elem_type == TensorProto.FLOAT for v in [*graph.input, *graph.output])
    weights = [init for init in graph.initializer if len(init.dims) == 2]
    assert weights and all(init.data_type == TensorProto.FLOAT16 for init in weights)
    types = _types(proto)
    sensitive = [node for node in graph.node if node.op_type in FP32_OPS]
    assert {"LayerNormalization", "Softmax", "Sigmoid"} <= {node.op_type for node in sensitive}
    for node in sensitive:
        assert types.get(node.input[0]) == TensorProto.FLOAT, (node.op_type, node.name)


def test_int8_quantises_weight_matmuls_only(decoder_fp32: onnx.ModelProto) -> None:
    proto = convert(decoder_fp32, "int8")
    weights = {init.name for init in decoder_fp32.graph.initializer}
    fp32_ops = decoder_fp32.graph.node
    rotations = [n for n in fp32_ops if n.op_type == "MatMul" and n.name.startswith(ROTATE_HALF_PREFIX)]
    linear = sum(
        1
        for n in fp32_ops
        if n.op_type == "Gemm" or (n.op_type == "MatMul" and n.input[1] in weights and n not in rotations)
    )
    attention = sum(1 for n in fp32_ops if n.op_type == "MatMul" and n.input[1] not in weights)
    # 4 blocks x 2 streams x 8 projections + decoder_embed x 2 + pose MLP (6 Gemm) x 2 streams
    assert linear == 4 * 2 * 8 + 2 + 2 * 6
    # RoPE on q and k of self and cross attention, 4 blocks x 2 streams
    assert len(rotations) == 4 * 2 * 2 * 2
    ops = [node.op_type for node in proto.graph.node]
    assert ops.count("MatMulInteger") == linear
    # q.k and attn.v of self and cross attention and the exact RoPE rotations stay float
    assert attention == 4 * 2 * 2 * 2
    assert ops.count("MatMul") == attention + len(rotations)
    graph = proto.graph
    assert all(v.type.tensor_type.elem_type == TensorProto.FLOAT for v in [*graph.input, *graph.output])


def test_int8_point_head_quantises_convs_outside_the_final_head(tiny_model: STA) -> None:
    fp32 = trace_to_onnx("point_head", tiny_model)
    feeds = point_head_calibration(tiny_model)
    proto = convert(fp32, "int8", feeds)
    graph = proto.graph
    produced_by = {out: node.op_type for node in graph.node for out in node.output}
    convs = [node for node in graph.node if node.op_type in ("Conv", "ConvTranspose")]
    head = [node for node in convs if FP32_CONV_SCOPE in node.name or node.op_type == "ConvTranspose"]
    # the final head's 3 convs and the 2 ConvTransposes keep fp32 weights; the other 25 convs read int8 ones
    assert len(convs) == 32 and len(head) == 5
    for node in convs:
        dequantised = produced_by.get(node.input[1]) == "DequantizeLinear"
        assert dequantised == (node not in head), node.name
    assert all(v.type.tensor_type.elem_type == TensorProto.FLOAT for v in [*graph.input, *graph.output])
    session = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    reference = ort.InferenceSession(fp32.SerializeToString(), providers=["CPUExecutionProvider"])
    pts3d, _ = session.run(None, feeds[0])
    expected, _ = reference.run(None, feeds[0])
    # the tiny head alone measured 5% of the pointmap scale off fp32
    assert np.abs(pts3d - expected).max() <= 0.1 * np.abs(expected).max()
