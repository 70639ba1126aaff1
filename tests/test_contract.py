"""Manifest schema: round trip and one typed error per way a manifest can be wrong."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from conftest import TINY_MODEL

from vista_edge.contract import (
    DECODER,
    ENCODER,
    MANIFEST_NAME,
    POINT_HEAD,
    ROLES,
    graph_io,
    manifest_from_json,
    read_manifest,
    write_manifest,
)
from vista_edge.errors import ModelError


@pytest.fixture()
def manifest_json() -> dict:
    return json.loads((TINY_MODEL / MANIFEST_NAME).read_text())


def test_committed_manifest_round_trips(manifest_json: dict, tmp_path: Path) -> None:
    manifest = manifest_from_json(manifest_json)
    assert manifest.precision == "fp32" and manifest.opset >= 17
    assert set(manifest.graphs) == set(ROLES)
    write_manifest(tmp_path, manifest)
    assert read_manifest(tmp_path) == manifest


def test_graph_io_names_are_the_contract() -> None:
    assert [t.name for t in graph_io(ENCODER, 1024, 768).inputs] == ["image"]
    decoder = graph_io(DECODER, 1024, 768)
    assert [t.name for t in decoder.inputs] == ["tokens_i", "tokens_j"]
    names = ["rot9_ij", "t_ij", "conf_ij", "hidden_ij", "rot9_ji", "t_ji", "conf_ji", "hidden_ji"]
    assert [t.name for t in decoder.outputs] == names
    assert decoder.outputs[3].shape == (1, 3, 196, 768)
    head = graph_io(POINT_HEAD, 1024, 768)
    assert [(t.name, t.shape) for t in head.outputs] == [("pts3d", (224, 224, 3)), ("conf", (224, 224))]


def _broken(data: dict, path: tuple, value: object) -> dict:
    data = copy.deepcopy(data)
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("format_version",), 99, "format version 99"),
        (("format_version",), KeyError, "lacks 'format_version'"),
        (("precision",), "int4", "unknown precision"),
        (("opset",), 11, "opset 11"),
        (("model_config", "enc_embed_dim"), "64", "must be int"),
        (("graphs", "decoder"), KeyError, "lacks 'decoder'"),
        (("graphs", "encoder", "file"), "../encoder.onnx", "plain name"),
        (("graphs", "encoder", "inputs", 0, "name"), "img", "does not match the contract"),
        (("graphs", "point_head", "outputs", 0, "shape"), [1, 224, 224, 3], "does not match the contract"),
        (("model_config", "dec_embed_dim"), 128, "does not match the contract"),
    ],
)
def test_invalid_manifest_is_a_model_error(manifest_json: dict, path: tuple, value: object, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        manifest_from_json(_broken(manifest_json, path, value))


def test_read_manifest_errors(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        read_manifest(tmp_path / "nowhere")
    with pytest.raises(ModelError, match=r"manifest\.json is missing"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST_NAME).write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        read_manifest(tmp_path)
    (tmp_path / MANIFEST_NAME).write_text("[]")
    with pytest.raises(ModelError, match="not a JSON object"):
        read_manifest(tmp_path)
