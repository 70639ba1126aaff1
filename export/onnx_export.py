"""Trace one graph to ONNX with the TorchScript exporter and stamp the contract metadata.

The TorchScript exporter (dynamo=False) is used because the dynamo path fails on the
official data-dependent shapes (OFFICIAL_FACTS §12); opset 17 gives native LayerNorm.
Shapes are static (batch 1, 224x224), the RoPE tables are constants. The output is
byte-for-byte deterministic for a given torch version, so its sha256 identifies it.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from export.graphs import example_inputs, graph_module
from export.model import STA
from vista_edge.contract import METADATA_KEY, graph_io

OPSET = 17
ROTATE_HALF_PREFIX = "rope_rotate_half"  # names of the MatMuls that replace RoPE's slice/negate/concat


def trace_to_onnx(role: str, model: STA) -> onnx.ModelProto:
    """Export one graph of `model` in memory, I/O named by the contract."""
    io_spec = graph_io(role, model.config.enc_embed_dim, model.config.dec_embed_dim)
    input_names = [t.name for t in io_spec.inputs]
    buffer = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about constant shapes are expected here
        torch.onnx.export(
            graph_module(role, model),
            example_inputs(role, model),
            buffer,
            input_names=input_names,
            output_names=[t.name for t in io_spec.outputs],
            opset_version=OPSET,
            do_constant_folding=True,
            dynamo=False,
        )
    proto = onnx.load_from_string(buffer.getvalue())
    _merge_duplicate_constants(proto.graph)
    _bypass_weight_identities(proto.graph)
    _rotate_half_as_matmul(proto.graph)
    return proto


def _constant_values(graph: onnx.GraphProto) -> dict[str, np.ndarray]:
    values = {init.name: numpy_helper.to_array(init) for init in graph.initializer}
    for node in graph.node:
        if node.op_type == "Constant" and len(node.attribute) == 1 and node.attribute[0].name == "value":
            values[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
    return values


def _last_axis_slice(node: onnx.NodeProto, values: dict[str, np.ndarray], rank: int) -> tuple[int, int] | None:
    """(start, end) of a unit-step Slice along the last axis of a rank-`rank` tensor, else None."""
    if node.op_type != "Slice" or len(node.input) < 4 or any(name not in values for name in node.input[1:]):
        return None
    starts, ends, axes = (values[name].reshape(-1) for name in node.input[1:4])
    steps = values[node.input[4]].reshape(-1) if len(node.input) > 4 else np.ones(1, np.int64)
    if starts.size != 1 or steps[0] != 1 or axes[0] not in (-1, rank - 1):
        return None
    return int(starts[0]), int(ends[0])


def _rotate_half_as_matmul(graph: onnx.GraphProto) -> None:
    """Replace RoPE's rotate-half (4 last-axis slices, 2 negations, 1 concat) by x @ P.

    P is a signed permutation (entries 0 and +-1), so each output is exactly +-x[k]: the
    graph's values are unchanged bit for bit, while onnxruntime runs one small GEMM instead
    of seven memory-bound nodes per q/k rotation (measured ~10% of the transformer graphs).
    """
    values = _constant_values(graph)
    ranks = _ranks(graph)
    producer = {out: node for node in graph.node for out in node.output}
    consumers: dict[str, int] = {}
    for node in graph.node:
        for name in node.input:
            consumers[name] = consumers.get(name, 0) + 1
    replaced: dict[int, onnx.NodeProto] = {}
    dropped: set[int] = set()
    for node in graph.node:
        match = _rotate_half_pattern(node, producer, values, ranks)
        if match is None:
            continue
        parts, slices, quarter = match
        matrix = f"{ROTATE_HALF_PREFIX}_P{4 * quarter}"  # one shared initializer per head size
        if matrix not in values:
            values[matrix] = _rotate_half_matrix(quarter)
            graph.initializer.append(numpy_helper.from_array(values[matrix], matrix))
        name = f"{ROTATE_HALF_PREFIX}_{len(replaced)}"
        replaced[id(node)] = onnx.helper.make_node("MatMul", [slices[0].input[0], matrix], [node.output[0]], name=name)
        for helper in [*parts[0::2], *slices]:
            if all(consumers.get(out, 0) <= 1 for out in helper.output):
                dropped.add(id(helper))
    kept = [replaced.get(id(node), node) for node in graph.node if id(node) not in dropped]
    used = {name for node in kept for name in node.input} | {out.name for out in graph.output}
    kept = [node for node in kept if node.op_type != "Constant" or node.output[0] in used]
    del graph.node[:]
    graph.node.extend(kept)


def _rotate_half_pattern(
    node: onnx.NodeProto, producer: dict[str, onnx.NodeProto], values: dict[str, np.ndarray], ranks: dict[str, int]
) -> tuple[list[onnx.NodeProto], list[onnx.NodeProto], int] | None:
    """(the Concat's Neg/Slice inputs, the four last-axis Slices, the quarter length) when `node`
    is RoPE's rotate-half concat(-x[q:2q], x[0:q], -x[3q:4q], x[2q:3q]), else None."""
    if node.op_type != "Concat" or len(node.input) != 4:
        return None
    parts = [producer.get(name) for name in node.input]
    if any(p is None for p in parts) or [p.op_type for p in parts] != ["Neg", "Slice", "Neg", "Slice"]:
        return None
    slices = [producer.get(parts[0].input[0]), parts[1], producer.get(parts[2].input[0]), parts[3]]
    if any(s is None or s.op_type != "Slice" for s in slices) or len({s.input[0] for s in slices}) != 1:
        return None
    ranges = [_last_axis_slice(s, values, ranks.get(s.input[0], 0)) for s in slices]
    if any(r is None for r in ranges):
        return None
    quarter = ranges[1][1] - ranges[1][0]
    if ranges != [(quarter, 2 * quarter), (0, quarter), (3 * quarter, 4 * quarter), (2 * quarter, 3 * quarter)]:
        return None
    return parts, slices, quarter


def _ranks(graph: onnx.GraphProto) -> dict[str, int]:
    """Rank of every intermediate tensor, by ONNX shape inference on the weight-free graph."""
    skeleton = onnx.GraphProto()
    skeleton.CopyFrom(graph)
    for init in skeleton.initializer:
        init.ClearField("raw_data")
        init.ClearField("float_data")  # shapes are all inference needs; weights stay out of the copy
    model = onnx.helper.make_model(skeleton, opset_imports=[onnx.helper.make_opsetid("", OPSET)])
    inferred = onnx.shape_inference.infer_shapes(model).graph
    return {info.name: len(info.type.tensor_type.shape.dim) for info in [*inferred.input, *inferred.value_info]}


def _rotate_half_matrix(quarter: int) -> np.ndarray:
    """P with x @ P == concat(-x[q:2q], x[0:q], -x[3q:4q], x[2q:3q]) for the last axis of length 4q."""
    size = 4 * quarter
    matrix = np.zeros((size, size), np.float32)
    for j in range(quarter):
        matrix[quarter + j, j] = -1.0
        matrix[j, quarter + j] = 1.0
        matrix[3 * quarter + j, 2 * quarter + j] = -1.0
        matrix[2 * quarter + j, 3 * quarter + j] = 1.0
    return matrix


def _bypass_weight_identities(graph: onnx.GraphProto) -> None:
    """Feed weights straight to their consumers.

    The tracer routes a weight used twice (the shared decoder block runs on both streams)
    through Identity nodes; quantisers only recognise a MatMul whose B is an initializer.
    """
    initializers = {init.name for init in graph.initializer}
    outputs = {out.name for out in graph.output}
    renamed = {
        node.output[0]: node.input[0]
        for node in graph.node
        if node.op_type == "Identity" and node.input[0] in initializers and node.output[0] not in outputs
    }
    kept = [node for node in graph.node if not (node.op_type == "Identity" and node.output[0] in renamed)]
    _replace_nodes(graph, kept, renamed)


def _merge_duplicate_constants(graph: onnx.GraphProto) -> None:
    """Keep one copy of each identical Constant node (the tracer repeats the RoPE tables per use)."""
    first_by_value: dict[tuple, str] = {}
    renamed: dict[str, str] = {}
    kept = []
    for node in graph.node:
        if node.op_type == "Constant" and len(node.attribute) == 1 and node.attribute[0].name == "value":
            tensor = node.attribute[0].t
            key = (tensor.data_type, tuple(tensor.dims), tensor.SerializeToString())
            if key in first_by_value:
                renamed[node.output[0]] = first_by_value[key]
                continue
            first_by_value[key] = node.output[0]
        kept.append(node)
    _replace_nodes(graph, kept, renamed)


def _replace_nodes(graph: onnx.GraphProto, kept: list[onnx.NodeProto], renamed: dict[str, str]) -> None:
    """Make `kept` the graph's nodes, reading each renamed value from its replacement."""
    for node in kept:
        for index, name in enumerate(node.input):
            if name in renamed:
                node.input[index] = renamed[name]
    del graph.node[:]
    graph.node.extend(kept)


def stamp_metadata(proto: onnx.ModelProto, metadata: dict) -> None:
    """Replace the vista-edge entry of `metadata_props` with `metadata` as canonical JSON."""
    kept = [p for p in proto.metadata_props if p.key != METADATA_KEY]
    del proto.metadata_props[:]
    proto.metadata_props.extend(kept)
    entry = proto.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = json.dumps(metadata, sort_keys=True)
    proto.producer_name = "vista-export"


def save_graph(proto: onnx.ModelProto, path: Path) -> None:
    """The graph as one file; an OSError (full disk, file-size limit) is the caller's to word."""
    path.write_bytes(proto.SerializeToString())
