"""fp16 and int8 variants of an fp32 graph.

fp16 (for GPUs): weights and most arithmetic in half precision, graph I/O kept float32,
and the numerically touchy ops (LayerNorm, softmax, the exp/norm post-processing, sigmoid)
kept in float32.

int8 (for CPUs): dynamic quantisation of the layers with constant weights (MatMul, and the
pose MLP's Gemm); the attention q.k and attn.v products stay float, as do RoPE's exact
sign-permutation MatMuls; activations are quantised per run. Graphs given calibration
inputs (the point head) also get static QDQ int8 (per-channel weights, MinMax activation
ranges) on every Conv outside the final DPT head, which onnxruntime runs as QLinearConv.
The final head convs (112 and 224 px, feeding exp/conf), the ConvTransposes and the
encoder's patch embedding stay fp32. Measured on the full-size network: dynamic ConvInteger
was 6x slower than fp32 Conv on this CPU; static int8 on all 30 convs made the point head
2.2x faster but its pointmap error alone 0.29 (0.25 chained, limit 0.2); without the three
head convs it runs in 0.71-0.80x of fp32's time, chained error 0.16 (0.18 with no conv int8).
Entropy and percentile calibration, symmetric activations and subsets keeping only the
refinenet or the low-resolution convs were no better for error per ms saved.

`calibration_views` reads the user's own frames (`vista-export --calibration-images DIR|VIDEO`):
up to `MAX_CALIBRATION_FRAMES` evenly spaced frames, preprocessed exactly as SLAM keyframes
(`vista_edge.preprocess.crop_resize`), consecutive frames paired like keyframe passes.
"""

from __future__ import annotations

import itertools
import logging
import tempfile
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import onnx
from onnxconverter_common import float16
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_dynamic,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from export.onnx_export import ROTATE_HALF_PREFIX
from vista_edge.errors import InputError

Feeds = Sequence[Mapping[str, np.ndarray]]
Pairs = Sequence[tuple[np.ndarray, np.ndarray]]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
MAX_CALIBRATION_FRAMES = 32  # 31 pairs, 62 point-head runs: ranges settle well before (MinMax)

FP32_CONV_SCOPE = "/dpt/head/"  # the final DPT head's convs (full resolution) keep fp32 under int8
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


class _Feeds(CalibrationDataReader):
    """Calibration inputs in the quantiser's reader protocol (None when exhausted)."""

    def __init__(self, feeds: Feeds) -> None:
        self._feeds = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        feed = next(self._feeds, None)
        return None if feed is None else dict(feed)


def static_convs(proto: onnx.ModelProto) -> list[str]:
    """The Conv nodes that get static int8: all but the final head's."""
    return [node.name for node in proto.graph.node if node.op_type == "Conv" and FP32_CONV_SCOPE not in node.name]


def _quantise_convs(source: Path, target: Path, calibration: Feeds) -> None:
    """Static QDQ int8 of `static_convs`, activation ranges from the calibration runs."""
    prepared = source.with_name("prepared.onnx")
    quant_pre_process(source, prepared, skip_symbolic_shape=True)
    quantize_static(
        prepared,
        target,
        _Feeds(calibration),
        quant_format=QuantFormat.QDQ,
        op_types_to_quantize=["Conv"],
        nodes_to_quantize=static_convs(onnx.load(prepared, load_external_data=False)),
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        calibrate_method=CalibrationMethod.MinMax,
    )


def to_int8(proto: onnx.ModelProto, calibration: Feeds = ()) -> onnx.ModelProto:
    """Dynamic int8 of constant-weight MatMuls (per output channel); with `calibration`, static int8 convs."""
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
            if calibration:
                source.write_bytes(target.read_bytes())
                _quantise_convs(source, target, calibration)
        return onnx.load(target)


def convert(proto: onnx.ModelProto, precision: str, calibration: Feeds = ()) -> onnx.ModelProto:
    """`calibration`: sample inputs of this graph, used by int8 for static activation ranges."""
    if precision == "fp16":
        return to_fp16(proto)
    if precision == "int8":
        return to_int8(proto, calibration)
    return proto


def _evenly(count: int, limit: int) -> list[int]:
    return sorted({round(i * (count - 1) / (limit - 1)) for i in range(limit)}) if count > limit else list(range(count))


def _read_image(path: Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"--calibration-images: cannot read {path} as an image; remove it or convert it to PNG")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def _video_frames(path: Path, limit: int) -> list[np.ndarray]:
    import cv2

    capture = cv2.VideoCapture(str(path))
    try:
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        if not capture.isOpened() or count < 1:
            raise InputError(f"--calibration-images {path}: not a folder of images nor a video OpenCV can read")
        frames = []
        for index in _evenly(count, limit):
            capture.set(cv2.CAP_PROP_POS_FRAMES, index)
            ok, bgr = capture.read()
            if ok:
                frames.append(np.ascontiguousarray(bgr[:, :, ::-1]))
        return frames
    finally:
        capture.release()


def calibration_views(path: Path, limit: int = MAX_CALIBRATION_FRAMES) -> list[np.ndarray]:
    """224x224 uint8 RGB views of up to `limit` evenly spaced frames of a folder of images (sorted) or a video."""
    from vista_edge.preprocess import crop_resize

    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not files:
            raise InputError(
                f"--calibration-images {path} holds no images ({', '.join(IMAGE_SUFFIXES)}): "
                "give a folder of frames from your robot's camera, or a video"
            )
        frames = [_read_image(files[i]) for i in _evenly(len(files), limit)]
    elif path.is_file():
        frames = _video_frames(path, limit)
    else:
        raise InputError(f"--calibration-images {path} does not exist: give a folder of frames or a video file")
    if len(frames) < 2:
        raise InputError(f"--calibration-images {path}: {len(frames)} frame(s) read, at least 2 are needed (pairs)")
    try:
        return [crop_resize(frame) for frame in frames]
    except InputError as err:
        raise InputError(f"--calibration-images {path}: {err}") from None


def view_pairs(views: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Consecutive views paired, as keyframe passes pair neighbours."""
    return list(itertools.pairwise(views))
