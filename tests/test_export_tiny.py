"""The committed tiny model set is what `vista-export --tiny` produces, and it describes itself."""

from __future__ import annotations

import json
from pathlib import Path

import onnx
from conftest import TINY_MODEL

from export.cli import main
from vista_edge.contract import METADATA_KEY, ROLES, read_manifest, sha256_file


def test_regeneration_matches_committed_hashes(tmp_path: Path) -> None:
    assert main(["--tiny", "-o", str(tmp_path), "--no-verify"]) == 0
    committed, regenerated = read_manifest(TINY_MODEL), read_manifest(tmp_path)
    assert regenerated.checkpoint_sha256 == committed.checkpoint_sha256
    for role in ROLES:
        assert regenerated.graphs[role].sha256 == committed.graphs[role].sha256, role


def test_committed_files_match_their_manifest_and_are_small() -> None:
    manifest = read_manifest(TINY_MODEL)
    total = 0
    for entry in manifest.graphs.values():
        path = TINY_MODEL / entry.file
        assert sha256_file(path) == entry.sha256
        total += path.stat().st_size
    assert total < 5_000_000
    assert manifest.verification["errors"]["pts3d_i"] <= 1e-4


def test_metadata_props_carry_the_manifest_facts() -> None:
    manifest = read_manifest(TINY_MODEL)
    for role in ROLES:
        proto = onnx.load(TINY_MODEL / manifest.graphs[role].file, load_external_data=False)
        props = {p.key: p.value for p in proto.metadata_props}
        meta = json.loads(props[METADATA_KEY])
        assert meta == manifest.graph_metadata(role)
        assert meta["graph"]["role"] == role and meta["precision"] == "fp32"
        assert proto.opset_import[0].version == manifest.opset >= 17
        assert [i.name for i in proto.graph.input] == [t.name for t in manifest.graphs[role].io.inputs]
        assert not any(node.op_type in ("SVD", "Loop") for node in proto.graph.node)
