"""fp16 and int8 variants of an fp32 graph.

fp16 (for GPUs): weights and most arithmetic in half precision, graph I/O kept float32,
and the numerically touchy ops (LayerNorm, softmax, the exp/norm post-processing, sigmoid)
kept in float32. int8 (for CPUs): dynamic quantisation of the layers with constant weights
(MatMul, and the pose MLP's Gemm); the attention q.k and attn.v products stay float;
activations are quantised per run. The DPT convolutions stay fp32: ORT's dynamic ConvInteger
measured 6x slower than the fp32 Conv on this CPU.
"""

from __future__ import annotations

import logging
import tempfile
import warnings
from pathlib import Path

import onnx
from onnxconverter_common import float16
from onnxruntime.quantization import QuantType, quantize_dynamic

FP32_OPS = ["LayerNormalization", "Softmax", "Exp", "Sigmoid", "ReduceL2", "Div", "Clip", "Max", "Pow", "Sqrt"]


def to_fp16(proto: onnx.ModelProto) -> onnx.ModelProto:
    block = sorted(set(float16.DEFAULT_OP_BLOCK_LIST) | set(FP32_OPS))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tiny weights are flushed to fp16's range: expected, per value
        return float16.convert_float_to_float16(proto, keep_io_types=True, op_block_list=block)


def to_int8(proto: onnx.ModelProto) -> onnx.ModelProto:
    """Dynamic int8 quantisation of constant-weight MatMuls (per output channel)."""
    with tempfile.TemporaryDirectory(prefix="vista-int8-") as folder:
        source, target = Path(folder) / "fp32.onnx", Path(folder) / "int8.onnx"
        source.write_bytes(proto.SerializeToString())
        root = logging.getLogger()
        level = root.level
        root.setLevel(logging.ERROR)  # the quantiser logs a pre-processing hint on every call
        try:
            quantize_dynamic(
                source,
                target,
                op_types_to_quantize=["MatMul"],
                weight_type=QuantType.QInt8,
                per_channel=True,
                extra_options={"MatMulConstBOnly": True},
            )
        finally:
            root.setLevel(level)
        return onnx.load(target)


def convert(proto: onnx.ModelProto, precision: str) -> onnx.ModelProto:
    if precision == "fp16":
        return to_fp16(proto)
    if precision == "int8":
        return to_int8(proto)
    return proto
