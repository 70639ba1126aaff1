"""The ONNX contract between `vista-export` and the runtime: graph roles, I/O, manifest.

An export folder holds three graphs and `manifest.json`. The runtime learns everything
from the manifest (file names, hashes, tensor names and shapes, model widths, precision)
and refuses a folder whose manifest does not match this schema. The same facts go into
each graph's ONNX `metadata_props` under `METADATA_KEY`, so a lone graph file is still
self-describing.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

from vista_edge.errors import ModelError

FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"
METADATA_KEY = "vista_edge"
PRECISIONS = ("fp32", "fp16", "int8")
MIN_OPSET = 17

ENCODER = "encoder"
DECODER = "decoder"
POINT_HEAD = "point_head"
ROLES = (ENCODER, DECODER, POINT_HEAD)

IMAGE_SIZE = 224
NUM_TOKENS = 196
NUM_HOOKED = 3  # decoder states hooked by the DPT besides the encoder tokens


@dataclass(frozen=True)
class TensorSpec:
    """One graph input or output: fixed name, static shape (batch 1), dtype and what it holds."""

    name: str
    shape: tuple[int, ...]
    dtype: str
    meaning: str

    def to_json(self) -> dict:
        return {"name": self.name, "shape": list(self.shape), "dtype": self.dtype, "meaning": self.meaning}


@dataclass(frozen=True)
class GraphIO:
    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]


def _f32(name: str, shape: tuple[int, ...], meaning: str) -> TensorSpec:
    return TensorSpec(name, shape, "float32", meaning)


def _stream_outputs(stream: str, view: str, other: str, dec_dim: int) -> tuple[TensorSpec, ...]:
    return (
        _f32(f"rot9_{stream}", (1, 9), f"raw rotation 9-vector of view {view} in camera {other} (row-major, pre-SVD)"),
        _f32(f"t_{stream}", (1, 3), f"translation of camera {view} in camera {other}"),
        _f32(f"conf_{stream}", (1,), f"pose confidence of the {stream} stream, sigmoid in (0, 1)"),
        _f32(
            f"hidden_{stream}",
            (1, NUM_HOOKED, NUM_TOKENS, dec_dim),
            f"decoder states of the {stream} stream hooked by the point head of view {view}",
        ),
    )


def graph_io(role: str, enc_dim: int, dec_dim: int) -> GraphIO:
    """Expected I/O of a graph, given the encoder and decoder widths."""
    tokens = (1, NUM_TOKENS, enc_dim)
    if role == ENCODER:
        return GraphIO(
            (_f32("image", (1, 3, IMAGE_SIZE, IMAGE_SIZE), "RGB view normalised to [-1, 1], NCHW"),),
            (_f32("tokens", tokens, "encoder tokens (no final norm), row-major 14x14 grid"),),
        )
    if role == DECODER:
        return GraphIO(
            (
                _f32("tokens_i", tokens, "encoder tokens of view i"),
                _f32("tokens_j", tokens, "encoder tokens of view j"),
            ),
            _stream_outputs("ij", "i", "j", dec_dim) + _stream_outputs("ji", "j", "i", dec_dim),
        )
    if role == POINT_HEAD:
        return GraphIO(
            (
                _f32("tokens", tokens, "encoder tokens of the view"),
                _f32("hidden", (1, NUM_HOOKED, NUM_TOKENS, dec_dim), "hidden_ij for view i or hidden_ji for view j"),
            ),
            (
                _f32("pts3d", (IMAGE_SIZE, IMAGE_SIZE, 3), "pointmap in the view's own camera frame"),
                _f32("conf", (IMAGE_SIZE, IMAGE_SIZE), "point confidence, >= 1"),
            ),
        )
    raise ModelError(f"unknown graph role {role!r}; expected one of {', '.join(ROLES)}")


@dataclass(frozen=True)
class GraphEntry:
    role: str
    file: str
    sha256: str
    io: GraphIO

    def to_json(self) -> dict:
        return {
            "role": self.role,
            "file": self.file,
            "sha256": self.sha256,
            "inputs": [t.to_json() for t in self.io.inputs],
            "outputs": [t.to_json() for t in self.io.outputs],
        }


@dataclass(frozen=True)
class Manifest:
    """Everything the runtime needs to know about one export folder."""

    precision: str
    opset: int
    project_version: str
    checkpoint_sha256: str
    model_config: Mapping[str, object]
    graphs: Mapping[str, GraphEntry]
    verification: Mapping[str, object] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION

    @property
    def enc_dim(self) -> int:
        return int(self.model_config["enc_embed_dim"])  # type: ignore[call-overload]

    @property
    def dec_dim(self) -> int:
        return int(self.model_config["dec_embed_dim"])  # type: ignore[call-overload]

    def graph_metadata(self, role: str) -> dict:
        """The facts written into a graph's `metadata_props` (everything but file hashes)."""
        entry = self.graphs[role].to_json() if role in self.graphs else {"role": role}
        entry.pop("sha256", None)
        return {
            "format_version": self.format_version,
            "project_version": self.project_version,
            "precision": self.precision,
            "opset": self.opset,
            "checkpoint_sha256": self.checkpoint_sha256,
            "model_config": dict(self.model_config),
            "graph": entry,
        }

    def to_json(self) -> dict:
        data = asdict(self)
        data["model_config"] = dict(self.model_config)
        data["graphs"] = {role: entry.to_json() for role, entry in self.graphs.items()}
        data["verification"] = dict(self.verification)
        return data


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _require(data: Mapping, key: str, kind: type, where: str) -> object:
    if key not in data:
        raise ModelError(f"{where} lacks {key!r}; re-export the model with vista-export")
    value = data[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ModelError(f"{where}: {key!r} must be {kind.__name__}; re-export the model with vista-export")
    return value


def _parse_specs(items: object, where: str) -> tuple[TensorSpec, ...]:
    if not isinstance(items, list):
        raise ModelError(f"{where} must be a list; re-export the model with vista-export")
    specs = []
    for item in items:
        if not isinstance(item, dict):
            raise ModelError(f"{where} holds a non-object entry; re-export the model with vista-export")
        shape = _require(item, "shape", list, where)
        specs.append(
            TensorSpec(
                str(_require(item, "name", str, where)),
                tuple(int(d) for d in shape),  # type: ignore[attr-defined]
                str(_require(item, "dtype", str, where)),
                str(item.get("meaning", "")),
            )
        )
    return tuple(specs)


def manifest_from_json(data: object, source: str = MANIFEST_NAME) -> Manifest:
    """Parse and validate a manifest; any deviation from the contract is a ModelError."""
    if not isinstance(data, dict):
        raise ModelError(f"{source} is not a JSON object; re-export the model with vista-export")
    version = _require(data, "format_version", int, source)
    if version != FORMAT_VERSION:
        raise ModelError(
            f"{source} has format version {version}, this vista-edge reads {FORMAT_VERSION}; re-export the model"
        )
    precision = str(_require(data, "precision", str, source))
    if precision not in PRECISIONS:
        raise ModelError(f"{source}: unknown precision {precision!r}; expected one of {', '.join(PRECISIONS)}")
    opset = int(_require(data, "opset", int, source))  # type: ignore[call-overload]
    if opset < MIN_OPSET:
        raise ModelError(f"{source}: opset {opset} < {MIN_OPSET}; re-export the model with vista-export")
    config = _require(data, "model_config", dict, source)
    for key in ("enc_embed_dim", "dec_embed_dim"):
        _require(config, key, int, f"{source} model_config")  # type: ignore[arg-type]
    raw_graphs = _require(data, "graphs", dict, source)
    graphs = {}
    for role in ROLES:
        raw = _require(raw_graphs, role, dict, f"{source} graphs")  # type: ignore[arg-type]
        where = f"{source} graph {role!r}"
        entry = GraphEntry(
            role,
            str(_require(raw, "file", str, where)),  # type: ignore[arg-type]
            str(_require(raw, "sha256", str, where)),  # type: ignore[arg-type]
            GraphIO(
                _parse_specs(raw.get("inputs"), f"{where} inputs"), _parse_specs(raw.get("outputs"), f"{where} outputs")
            ),  # type: ignore[union-attr]
        )
        if Path(entry.file).name != entry.file:
            raise ModelError(f"{where}: file {entry.file!r} must be a plain name inside the export folder")
        graphs[role] = entry
    manifest = Manifest(
        precision=precision,
        opset=opset,
        project_version=str(data.get("project_version", "")),
        checkpoint_sha256=str(data.get("checkpoint_sha256", "")),
        model_config=config,  # type: ignore[arg-type]
        graphs=graphs,
        verification=data.get("verification", {}) if isinstance(data.get("verification"), dict) else {},
        format_version=version,  # type: ignore[arg-type]
    )
    for role in ROLES:
        expected = graph_io(role, manifest.enc_dim, manifest.dec_dim)
        got = manifest.graphs[role].io
        if _signature(expected) != _signature(got):
            raise ModelError(
                f"{source}: graph {role!r} I/O does not match the contract for widths "
                f"{manifest.enc_dim}/{manifest.dec_dim}; re-export the model with vista-export"
            )
    return manifest


def _signature(io: GraphIO) -> tuple:
    return tuple((t.name, t.shape, t.dtype) for t in io.inputs), tuple((t.name, t.shape, t.dtype) for t in io.outputs)


def read_manifest(folder: Path | str) -> Manifest:
    """Load `folder/manifest.json`; a missing or malformed file is a ModelError naming the fix."""
    path = Path(folder) / MANIFEST_NAME
    if Path(folder).is_file():
        raise ModelError(
            f"model {folder} is a file: --model takes the export folder that holds manifest.json "
            f"(here perhaps {Path(folder).parent})"
        )
    if not Path(folder).is_dir():
        raise ModelError(f"model folder {folder} does not exist; export one with vista-export CHECKPOINT -o {folder}")
    if not path.is_file():
        raise ModelError(f"{path} is missing; this is not a vista-export folder (run vista-export CHECKPOINT -o DIR)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ModelError(f"{path} is not valid JSON ({err}); re-export the model with vista-export") from None
    return manifest_from_json(data, str(path))


def write_manifest(folder: Path | str, manifest: Manifest) -> Path:
    path = Path(folder) / MANIFEST_NAME
    path.write_text(json.dumps(manifest.to_json(), indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path
