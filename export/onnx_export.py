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

import onnx
import torch

from export.graphs import example_inputs, graph_module
from export.model import STA
from vista_edge.contract import METADATA_KEY, graph_io
from vista_edge.errors import OutputError

OPSET = 17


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
    return proto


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
    for node in kept:
        for index, name in enumerate(node.input):
            if name in renamed:
                node.input[index] = renamed[name]
    del graph.node[:]
    graph.node.extend(kept)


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
    try:
        path.write_bytes(proto.SerializeToString())
    except OSError as err:
        raise OutputError(f"cannot write {path}: {err.strerror}; choose a writable folder with -o") from None
