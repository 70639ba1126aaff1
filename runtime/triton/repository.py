"""A Triton model repository from an export folder: one onnxruntime model per graph plus the stateful frontend.

Layout (`vista-edge triton-repo MODEL_DIR -o DIR`):

    DIR/encoder/config.pbtxt      DIR/encoder/VERSION/model.onnx       (likewise decoder, point_head)
    DIR/vista_frontend/config.pbtxt   DIR/vista_frontend/VERSION/{model.py, protocol.py, stateful.py}

The graphs have a static batch of 1 (the export's contract), so Triton cannot batch them; the
batching happens in front of them, on `vista_frontend`: Triton's sequence batcher (one sequence per
robot, `oldest` strategy = dynamic batching across robots). Every config is built as Triton's own
`ModelConfig` protobuf (from `tritonclient`) and read back through `text_format` before it is kept;
each graph's config carries the manifest's sha256 as a parameter, and the copied file is checked
against it.
"""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.triton import protocol as p
from vista_edge.contract import DECODER, ENCODER, POINT_HEAD, GraphEntry, read_manifest
from vista_edge.errors import ConfigError, ModelError, OutputError

GRAPH_MODELS = {ENCODER: "encoder", DECODER: "decoder", POINT_HEAD: "point_head"}  # the names BLS calls
HERE = Path(__file__).resolve().parent
DTYPES = {"float32": "TYPE_FP32", "float16": "TYPE_FP16", "uint8": "TYPE_UINT8", "int64": "TYPE_INT64"}


@dataclass(frozen=True)
class RepositoryOptions:
    """What the generated configs say; defaults are for a stock GPU server."""

    version: int = 1
    graph_instances: int = 1  # onnxruntime instances per graph
    gpu: bool = True  # graphs on KIND_GPU (False: KIND_CPU)
    tensorrt: bool = False  # onnxruntime's TensorRT accelerator for the graphs
    tensorrt_fp16: bool = True
    batching: bool = True  # robots' requests batched by the sequence batcher (oldest strategy; off: batch 1)
    max_batch: int = 8
    queue_delay_us: int = 2000
    max_robots: int = 16  # sequences the batcher holds at once
    robot_idle_s: float = 60.0  # a robot silent this long loses its slot and its cache (it sends START again)
    views_per_robot: int = 64
    graphs: str = "bls"  # bls: the repository's onnxruntime models; vista-edge: in-process (vista-edge serve)
    model_dir: str = ""  # for graphs=vista-edge
    providers: str = ""  # for graphs=vista-edge


def model_config_pb2() -> Any:
    """Triton's ModelConfig protobuf module, or one line naming the install."""
    try:
        from tritonclient.grpc import model_config_pb2 as pb2
    except ImportError:
        raise ConfigError("tritonclient is not installed: pip install -e '.[triton]'") from None
    return pb2


def to_pbtxt(config: dict) -> str:
    """`config` (ModelConfig fields as JSON) -> pbtxt text, through Triton's own protobuf."""
    from google.protobuf import json_format, text_format

    try:
        message = json_format.ParseDict(config, model_config_pb2().ModelConfig())
    except json_format.ParseError as err:
        raise ModelError(f"internal: not a Triton model config: {err}") from None
    return text_format.MessageToString(message)


def read_pbtxt(path: Path) -> Any:
    """A config.pbtxt parsed by Triton's ModelConfig protobuf; ConfigError naming the file otherwise."""
    from google.protobuf import text_format

    try:
        return text_format.Parse(path.read_text(encoding="utf-8"), model_config_pb2().ModelConfig())
    except (OSError, text_format.ParseError) as err:
        raise ConfigError(
            f"{path}: not a valid Triton model config ({err}); regenerate it with vista-edge triton-repo"
        ) from None


def _tensor(spec: Any) -> dict:
    return {"name": spec.name, "data_type": DTYPES[spec.dtype], "dims": list(spec.shape)}


def graph_config(name: str, entry: GraphEntry, options: RepositoryOptions) -> dict:
    """An onnxruntime-backend model for one graph (batch 1 as exported: max_batch_size 0)."""
    config: dict = {
        "name": name,
        "backend": "onnxruntime",
        "max_batch_size": 0,
        "input": [_tensor(t) for t in entry.io.inputs],
        "output": [_tensor(t) for t in entry.io.outputs],
        "instance_group": [{"count": options.graph_instances, "kind": "KIND_GPU" if options.gpu else "KIND_CPU"}],
        "version_policy": {"specific": {"versions": [options.version]}},
        "parameters": {"sha256": {"string_value": entry.sha256}, "role": {"string_value": entry.role}},
    }
    if options.tensorrt:
        precision = "FP16" if options.tensorrt_fp16 else "FP32"
        accelerator = {"name": "tensorrt", "parameters": {"precision_mode": precision}}
        config["optimization"] = {"execution_accelerators": {"gpu_execution_accelerator": [accelerator]}}
    return config


def frontend_config(enc_dim: int, options: RepositoryOptions) -> dict:
    """The stateful frontend (`protocol`): Python backend, one sequence per robot.

    The `oldest` strategy keeps `max_robots` sequences going at once; with batching off it hands
    the model one request per execution (`direct` would give the whole model to one robot at a time)."""

    def t(name: str, dtype: str, dims: list[int], optional: bool | None = None) -> dict:
        tensor = {"name": name, "data_type": dtype, "dims": dims}
        return tensor if optional is None else {**tensor, "optional": optional}

    wire = {"fp32": "TYPE_FP32", "fp16": "TYPE_FP16"}
    outputs = [t(p.POSE_RAW, "TYPE_FP32", [2, 12]), t(p.POSE_CONF, "TYPE_FP32", [2]), t(p.MISSING, "TYPE_INT64", [2])]
    for name, dtype in wire.items():
        outputs += [
            t(p.wire_name(p.TOKENS, name), dtype, [1, 196, enc_dim]),
            t(p.wire_name(p.PTS3D, name), dtype, [2, 224, 224, 3]),
            t(p.wire_name(p.PTS_CONF, name), dtype, [2, 224, 224]),
        ]
    batch = options.max_batch if options.batching else 1
    oldest = {
        "max_candidate_sequences": options.max_robots,
        "preferred_batch_size": [batch],
        "max_queue_delay_microseconds": options.queue_delay_us if options.batching else 0,
    }
    corrid = {"kind": "CONTROL_SEQUENCE_CORRID", "data_type": "TYPE_UINT64"}
    parameters = {
        "graphs": options.graphs,
        "views_per_robot": str(options.views_per_robot),
        "model_dir": options.model_dir,
        "providers": options.providers,
    }
    return {
        "name": p.MODEL_NAME,
        "backend": "python",
        "max_batch_size": batch,
        "input": [
            t(p.OP, "TYPE_INT32", [1]),
            t(p.VIEWS, "TYPE_INT64", [2]),
            t(p.IMAGE, "TYPE_UINT8", [224, 224, 3], optional=True),
            t(p.TOKENS_IN, "TYPE_FP32", [1, 196, enc_dim], optional=True),
            t(p.MIN_CONF, "TYPE_FP64", [1], optional=True),
        ],
        "output": outputs,
        "sequence_batching": {
            "max_sequence_idle_microseconds": int(options.robot_idle_s * 1e6),
            "control_input": [{"name": p.ROBOT, "control": [corrid]}],
            "oldest": oldest,
        },
        "instance_group": [{"count": 1, "kind": "KIND_CPU"}],
        "version_policy": {"specific": {"versions": [options.version]}},
        "parameters": {key: {"string_value": value} for key, value in parameters.items()},
    }


def _write_config(folder: Path, config: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "config.pbtxt"
    path.write_text(to_pbtxt(config), encoding="utf-8")
    read_pbtxt(path)  # what Triton will parse


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_repository(
    model_dir: str | Path, out: str | Path, options: RepositoryOptions, overwrite: bool = False
) -> Path:
    """Write the repository for `model_dir` into `out`; returns `out`. `graphs=vista-edge` writes the frontend only."""
    model_dir, out = Path(model_dir), Path(out)
    manifest = read_manifest(model_dir)
    model_config_pb2()  # tritonclient missing: one line before anything is written
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise OutputError(f"{out} is not empty: choose another -o folder or pass --overwrite")
        shutil.rmtree(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        version = str(options.version)
        if options.graphs == "bls":
            for role, name in GRAPH_MODELS.items():
                entry = manifest.graphs[role]
                target = out / name / version / "model.onnx"
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(model_dir / entry.file, target)
                if _sha256(target) != entry.sha256:
                    raise ModelError(f"{model_dir / entry.file} does not match its manifest sha256: re-export it")
                _write_config(out / name, graph_config(name, entry, options))
        code = out / p.MODEL_NAME / version
        code.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(HERE / "python_model.py", code / "model.py")
        for module in ("protocol.py", "stateful.py"):
            shutil.copyfile(HERE / module, code / module)
        shutil.copyfile(model_dir / "manifest.json", code / "manifest.json")
        _write_config(out / p.MODEL_NAME, frontend_config(manifest.enc_dim, options))
    except OSError as err:
        raise OutputError(
            f"cannot write the model repository in {out} ({err.strerror}): choose another -o folder"
        ) from None
    return out
