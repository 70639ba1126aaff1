"""`TritonFrontend`: the Frontend protocol on a remote stateful frontend, over gRPC (`tritonclient` only).

A keyframe's image goes up once (`ENCODE`); its tokens come back (the SLAM core keeps them for
loop retrieval and the robot for a local fallback) and stay in the server's cache under a view id.
A pair is asked for by the two ids; when the server no longer holds one (evicted, or restarted),
the robot sends its tokens back (`PUT`) and asks again. The robot is one sequence of Triton's
sequence batcher: its correlation id goes with every request, START with the first one (and again
when the server has forgotten the sequence). The pose SVD runs here, as it does locally, so fp32
on the wire gives the local frontend's results.

A transport failure or a call slower than the address's timeout raises `UnreachableError`;
`runtime.triton.resilient` decides what to do about it.
"""

from __future__ import annotations

import atexit
import contextlib
import random
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from runtime.triton import protocol as p
from runtime.triton.address import TritonAddress
from vista_edge.errors import InputError, RemoteError
from vista_edge.frontend import IMAGE_SIZE, EncodedView, PairResult
from vista_edge.pose_head import pose_from_outputs


class UnreachableError(Exception):
    """The server did not answer in time (down, unreachable, too slow); the call may be retried."""


@dataclass(frozen=True)
class RemoteView(EncodedView):
    """An encoded view and its id in this robot's cache on the server."""

    view_id: int = -1


@dataclass
class WireStats:
    """Bytes of tensor payload each way and each call's round trip."""

    calls: int = 0
    bytes_up: int = 0
    bytes_down: int = 0
    latency_s: list[float] = field(default_factory=list)
    by_op: dict[str, list[int]] = field(default_factory=dict)  # op -> [calls, bytes up, bytes down]

    def add(self, op: str, up: int, down: int, seconds: float) -> None:
        self.calls += 1
        self.bytes_up += up
        self.bytes_down += down
        self.latency_s.append(seconds)
        row = self.by_op.setdefault(op, [0, 0, 0])
        row[0], row[1], row[2] = row[0] + 1, row[1] + up, row[2] + down


TRANSIENT = ("UNAVAILABLE", "DEADLINE_EXCEEDED", "Deadline Exceeded", "CANCELLED", "failed to connect", "Socket closed")


def _is_transient(err: Exception) -> bool:
    return any(mark in str(err) for mark in TRANSIENT) or "unknown model" in str(err).lower()


class TritonFrontend:
    """`TritonFrontend(parse_address("triton://host:8001"))`; `check()` once before the first call."""

    def __init__(self, address: TritonAddress, robot_id: int | None = None) -> None:
        import tritonclient.grpc as grpcclient

        self._grpc = grpcclient
        self.address = address
        self.robot_id = robot_id if robot_id is not None else random.SystemRandom().randrange(1, 2**63)
        self.stats = WireStats()
        self._client = grpcclient.InferenceServerClient(address.target)
        self._started = False
        self._next_view = 0
        atexit.register(self.close)  # a robot that exits frees its slot on the server

    def check(self) -> None:
        """UnreachableError unless the server answers and has the frontend model ready."""
        try:
            ready = self._client.is_model_ready(p.MODEL_NAME, client_timeout=self.address.timeout_s)
        except Exception as err:
            raise UnreachableError(f"{self.address}: {_short(err)}") from None
        if not ready:
            raise UnreachableError(
                f"{self.address} has no {p.MODEL_NAME} model ready (serve one: vista-edge serve MODEL)"
            )

    def new_view_id(self) -> int:
        self._next_view += 1
        return self._next_view - 1

    def encode(self, image_rgb_u8: np.ndarray, view_id: int | None = None) -> RemoteView:
        """Upload one preprocessed view; its tokens come back and stay on the server under `view_id`."""
        image = np.asarray(image_rgb_u8)
        if image.shape != (IMAGE_SIZE, IMAGE_SIZE, 3) or image.dtype != np.uint8:
            raise InputError(
                f"encode expects a ({IMAGE_SIZE}, {IMAGE_SIZE}, 3) uint8 RGB view, got {image.shape} {image.dtype}; "
                "run vista_edge.preprocess.crop_resize first"
            )
        view_id = self.new_view_id() if view_id is None else view_id
        inputs = {p.OP: np.array([[p.OP_ENCODE]], np.int32), p.VIEWS: np.array([[view_id, -1]], np.int64)}
        inputs[p.IMAGE] = np.ascontiguousarray(image[None])
        out = self._infer("encode", inputs, p.output_names(p.OP_ENCODE, self.address.wire))
        tokens = out[p.wire_name(p.TOKENS, self.address.wire)][0].astype(np.float32)
        return RemoteView(tokens=tokens, view_id=view_id)

    def put(self, view: RemoteView) -> None:
        """Give the server back a view's tokens (after an eviction or a restart)."""
        inputs = {p.OP: np.array([[p.OP_PUT]], np.int32), p.VIEWS: np.array([[view.view_id, -1]], np.int64)}
        inputs[p.TOKENS_IN] = np.ascontiguousarray(view.tokens[None], np.float32)
        self._infer("put", inputs, p.output_names(p.OP_PUT, self.address.wire))

    def associate(self, view_i: EncodedView, view_j: EncodedView, *, min_pose_conf: float | None = None) -> PairResult:
        """The pair (i, j) by view id; views the server lacks are sent back once."""
        views = {}
        for name, view in (("view_i", view_i), ("view_j", view_j)):
            if not isinstance(view, RemoteView):
                raise InputError(f"{name} was not encoded by a remote frontend; encode it with this frontend")
            views[view.view_id] = view
        inputs = {
            p.OP: np.array([[p.OP_PAIR]], np.int32),
            p.VIEWS: np.array([[view_i.view_id, view_j.view_id]], np.int64),
            p.MIN_CONF: np.array([[np.nan if min_pose_conf is None else min_pose_conf]], np.float64),
        }
        names = p.output_names(p.OP_PAIR, self.address.wire)
        out = self._infer("pair", inputs, names)
        missing = [int(v) for v in out[p.MISSING].reshape(-1) if v >= 0]
        if missing:
            for view_id in dict.fromkeys(missing):
                self.put(views[view_id])
            out = self._infer("pair", inputs, names)
            if (out[p.MISSING] >= 0).any():
                raise RemoteError(f"{self.address} keeps no tokens: its cache holds fewer than 2 views; restart it")
        return self._pair(out)

    def _pair(self, out: dict[str, np.ndarray]) -> PairResult:
        raw, conf = out[p.POSE_RAW][0], out[p.POSE_CONF][0]
        poses = {
            "pose_ij": pose_from_outputs(raw[0, :9], raw[0, 9:]),
            "conf_ij": float(conf[0]),
            "pose_ji": pose_from_outputs(raw[1, :9], raw[1, 9:]),
            "conf_ji": float(conf[1]),
        }
        pts3d = out.get(p.wire_name(p.PTS3D, self.address.wire))
        if pts3d is None:
            return PairResult(**poses)
        pts3d = pts3d[0].astype(np.float32, copy=False)
        confs = out[p.wire_name(p.PTS_CONF, self.address.wire)][0].astype(np.float32, copy=False)
        return PairResult(**poses, pts3d_i=pts3d[0], conf_i=confs[0], pts3d_j=pts3d[1], conf_j=confs[1])

    def _infer(
        self, op: str, inputs: dict[str, np.ndarray], names: tuple[str, ...], end: bool = False
    ) -> dict[str, np.ndarray]:
        grpc = self._grpc
        tensors = []
        for name, value in inputs.items():
            tensor = grpc.InferInput(name, list(value.shape), grpc.np_to_triton_dtype(value.dtype))
            tensor.set_data_from_numpy(value)
            tensors.append(tensor)
        outputs = [grpc.InferRequestedOutput(name) for name in names]
        start = time.perf_counter()
        result = self._call(tensors, outputs, end)
        seconds = time.perf_counter() - start
        arrays = {name: result.as_numpy(name) for name in names}
        arrays = {name: value for name, value in arrays.items() if value is not None}
        up = sum(value.nbytes for value in inputs.values())
        self.stats.add(op, up, sum(value.nbytes for value in arrays.values()), seconds)
        return arrays

    def _call(self, tensors: list[Any], outputs: list[Any], end: bool) -> Any:
        """One infer; START again when the server has lost this robot's sequence (restarted, or idle too long)."""
        for _ in range(2):
            try:
                result = self._client.infer(
                    p.MODEL_NAME,
                    tensors,
                    outputs=outputs,
                    sequence_id=self.robot_id,
                    sequence_start=not self._started,
                    sequence_end=end,
                    parameters={p.WIRE_PARAMETER: self.address.wire},
                    client_timeout=self.address.timeout_s,
                )
            except Exception as err:
                if "START flag" in str(err) and self._started:
                    self._started = False
                    continue
                if _is_transient(err):
                    raise UnreachableError(f"{self.address}: {_short(err)}") from None
                raise RemoteError(f"{self.address} refused a request: {_short(err)}") from None
            self._started = True
            return result
        raise RemoteError(f"{self.address} does not accept this robot's sequence; restart the server")

    def close(self) -> None:
        """Tell the server this robot is done (its sequence slot and cache go now, not after the idle time)."""
        if self._started:
            inputs = {p.OP: np.array([[p.OP_END]], np.int32), p.VIEWS: np.array([[-1, -1]], np.int64)}
            with contextlib.suppress(UnreachableError, RemoteError):
                self._infer("end", inputs, (p.MISSING,), end=True)
            self._started = False
        self._client.close()

    def reconnect(self) -> None:
        """A fresh channel (gRPC's own reconnect backs off for up to two minutes)."""
        self._client.close()
        self._client = self._grpc.InferenceServerClient(self.address.target)


def _short(err: Exception) -> str:
    return " ".join(str(err).split())[:200]
