"""fp16 and int8 variants of an fp32 graph.

fp16 (for GPUs): weights and most arithmetic in half precision, graph I/O kept float32,
and the numerically touchy ops (LayerNorm, softmax, the exp/norm post-processing, sigmoid)
kept in float32.

int8 (for CPUs): dynamic quantisation of the layers with constant weights (MatMul, and the
pose MLP's Gemm); the attention q.k and attn.v products stay float, as do RoPE's exact
sign-permutation MatMuls; activations are quantised per run. The DPT convolutions stay
fp32: ORT's dynamic ConvInteger measured 6x slower than the fp32 Conv on this CPU, and
static QDQ int8 (QLinearConv, 2.4x faster) pushed the full-size pointmap error past the
int8 tolerance (maps 0.25 > 0.2; 0.18 with fp32 convolutions).
"""

from __future__ import annotations

import logging
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import onnx
from onnxconverter_common import float16
from onnxruntime.quantization import QuantType, quantize_dynamic

from export.onnx_export import ROTATE_HALF_PREFIX

FP32_OPS = ["LayerNormalization", "Softmax", "Exp", "Sigmoid", "ReduceL2", "Div", "Clip", "Max", "Pow", "Sqrt"]


def to_fp16(proto: onnx.ModelProto) -> onnx.ModelProto:
    block = sorted(set(float16.DEFAULT_OP_BLOCK_LIST) | set(FP32_OPS))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tiny weights are flushed to fp16's range: expected, per value
        return float16.convert_float_to_float16(proto, keep_io_types=True, op_block_list=block)


@contextmanager
def _quiet_quantiser() -> Iterator[None]:
    """The quantiser logs a pre-processing hint on every call."""
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)
    try:
        yield
    finally:
        root.setLevel(level)


def to_int8(proto: onnx.ModelProto) -> onnx.ModelProto:
    """Dynamic int8 quantisation of constant-weight MatMuls (per output channel)."""
    exact = [node.name for node in proto.graph.node if node.name.startswith(ROTATE_HALF_PREFIX)]
    with tempfile.TemporaryDirectory(prefix="vista-int8-") as folder:
        source, target = Path(folder) / "fp32.onnx", Path(folder) / "int8.onnx"
        source.write_bytes(proto.SerializeToString())
        with _quiet_quantiser():
            quantize_dynamic(
                source,
                target,
                op_types_to_quantize=["MatMul"],
                nodes_to_exclude=exact,
                weight_type=QuantType.QInt8,
                per_channel=True,
                extra_options={"MatMulConstBOnly": True},
            )
        return onnx.load(target)


def convert(proto: onnx.ModelProto, precision: str) -> onnx.ModelProto:
    if precision == "fp16":
        return to_fp16(proto)
    if precision == "int8":
        return to_int8(proto)
    return proto
