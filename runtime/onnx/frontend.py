"""`OnnxFrontend`: the STA network on onnxruntime, implementing `vista_edge.frontend.Frontend`.

Everything about the graphs (files, tensor names, widths) comes from the export folder's
manifest. The encoder runs once per view (the caller caches the `EncodedView`); a pair
runs the decoder with both pose streams, and the point head only when the pair is kept,
as the official pipeline skips it for rejected loop candidates. Never imports torch.

The decoder's hooked hidden states go to the point head through onnxruntime I/O binding:
on CUDA / TensorRT they stay in GPU memory between the two graphs, on the CPU they stay the
`OrtValue` the decoder wrote (no copy into NumPy and back). `io_binding=False` uses plain
`session.run` (the parity reference in the tests).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from runtime.onnx.providers import ProviderChoice, ProviderPlan, as_choice, engine_cache_root
from runtime.onnx.providers import model_digest as _model_digest
from runtime.onnx.sessions import create_session, plan_providers, report_providers
from vista_edge.contract import DECODER, ENCODER, NUM_TOKENS, POINT_HEAD, Manifest, read_manifest
from vista_edge.errors import InputError
from vista_edge.frontend import IMAGE_SIZE, EncodedView, PairResult
from vista_edge.pose_head import pose_from_outputs
from vista_edge.preprocess import normalize

GPU_MEMORY = {"CUDAExecutionProvider": "cuda", "TensorrtExecutionProvider": "cuda"}


class OnnxFrontend:
    """Load an export folder: `OnnxFrontend("model_dir", providers="cuda,cpu")`.

    `providers` takes `"tensorrt,cuda,cpu"`-style text, a list of ORT names or aliases, or a
    `ProviderChoice`, in order of preference (CPU is always last); None tries TensorRT, CUDA,
    then CPU, whichever this onnxruntime build has. `provider_options` are `PROVIDER.OPTION=VALUE`
    rows of `runtime.onnx.providers.PROVIDERS`; `threads` is `cpu.threads` unless that is given.
    `check_hashes` re-hashes each graph against the manifest.
    """

    def __init__(
        self,
        model_dir: str | Path,
        providers: ProviderChoice | str | Sequence[str] | None = None,
        *,
        provider_options: Sequence[str] = (),
        check_hashes: bool = True,
        threads: int | None = None,
        io_binding: bool = True,
    ) -> None:
        self.model_dir = Path(model_dir)
        self.manifest: Manifest = read_manifest(self.model_dir)
        choice = as_choice(providers, provider_options).with_default("cpu", "threads", threads)
        self.plan: ProviderPlan = plan_providers(choice, engine_cache_root() / self.model_digest)
        self.providers = self.plan.names
        self._sessions = {
            role: create_session(self.model_dir, self.manifest.graphs[role], self.plan, check_hash=check_hashes)
            for role in (ENCODER, DECODER, POINT_HEAD)
        }
        self.used_providers = {role: session.get_providers() for role, session in self._sessions.items()}
        self.provider_warnings = report_providers(self.plan, self.used_providers)
        self.io_binding = io_binding
        self._decoder_outputs = [spec.name for spec in self.manifest.graphs[DECODER].io.outputs]
        self.hidden_device = self._hidden_device()

    @property
    def model_digest(self) -> str:
        return _model_digest(entry.sha256 for entry in self.manifest.graphs.values())

    def _hidden_device(self) -> tuple[str, int]:
        """Where the hidden states live between decoder and point head: the GPU when both run there."""
        first = {role: self.used_providers[role][0] for role in (DECODER, POINT_HEAD)}
        devices = set()
        for name in first.values():
            options = dict(self.plan.providers).get(name, {})
            devices.add((GPU_MEMORY.get(name, "cpu"), int(options.get("device_id", 0))))
        return devices.pop() if len(devices) == 1 else ("cpu", 0)

    @property
    def token_shape(self) -> tuple[int, int, int]:
        return (1, NUM_TOKENS, self.manifest.enc_dim)

    def encode(self, image_rgb_u8: np.ndarray) -> EncodedView:
        """(224, 224, 3) uint8 RGB, already preprocessed -> encoder tokens (1, 196, Ce) float32."""
        image = np.asarray(image_rgb_u8)
        if image.shape != (IMAGE_SIZE, IMAGE_SIZE, 3) or image.dtype != np.uint8:
            raise InputError(
                f"encode expects a ({IMAGE_SIZE}, {IMAGE_SIZE}, 3) uint8 RGB view, got {image.shape} {image.dtype}; "
                "run vista_edge.preprocess.crop_resize first"
            )
        (tokens,) = self._sessions[ENCODER].run(None, {"image": normalize(image)})
        return EncodedView(tokens=tokens)

    def _tokens(self, view: EncodedView, name: str) -> np.ndarray:
        tokens = view.tokens
        if not isinstance(tokens, np.ndarray) or tokens.shape != self.token_shape or tokens.dtype != np.float32:
            got = getattr(tokens, "shape", type(tokens).__name__)
            raise InputError(
                f"{name} does not hold this model's tokens {self.token_shape} float32 (got {got}); "
                "encode it with this frontend"
            )
        return tokens

    def associate(self, view_i: EncodedView, view_j: EncodedView, *, min_pose_conf: float | None = None) -> PairResult:
        """Decoder + pose head for (i, j); point head for both views unless conf_ij < min_pose_conf."""
        tokens_i, tokens_j = self._tokens(view_i, "view_i"), self._tokens(view_j, "view_j")
        rot9_ij, t_ij, conf_ij, hidden_ij, rot9_ji, t_ji, conf_ji, hidden_ji = self.decode(tokens_i, tokens_j)
        poses = {
            "pose_ij": pose_from_outputs(rot9_ij[0], t_ij[0]),
            "conf_ij": float(conf_ij[0]),
            "pose_ji": pose_from_outputs(rot9_ji[0], t_ji[0]),
            "conf_ji": float(conf_ji[0]),
        }
        if min_pose_conf is not None and poses["conf_ij"] < min_pose_conf:
            return PairResult(**poses)
        pts3d_i, conf_i = self.points(tokens_i, hidden_ij)
        pts3d_j, conf_j = self.points(tokens_j, hidden_ji)
        return PairResult(**poses, pts3d_i=pts3d_i, conf_i=conf_i, pts3d_j=pts3d_j, conf_j=conf_j)

    def decode(self, tokens_i: np.ndarray, tokens_j: np.ndarray) -> list[Any]:
        """The decoder's raw outputs (rot9, t, conf, hidden per stream); with I/O binding the hidden
        states stay OrtValues on their device for `points`."""
        feeds = {"tokens_i": tokens_i, "tokens_j": tokens_j}
        return self._decode_bound(feeds) if self.io_binding else self._decode(feeds)

    def points(self, tokens: np.ndarray, hidden: Any) -> tuple[np.ndarray, np.ndarray]:
        """The point head on one view's tokens and its decoder hidden state: (pts3d, conf)."""
        return self._points_bound(tokens, hidden) if self.io_binding else self._points(tokens, hidden)

    def _decode(self, feeds: dict[str, np.ndarray]) -> list[Any]:
        return self._sessions[DECODER].run(None, feeds)

    def _decode_bound(self, feeds: dict[str, np.ndarray]) -> list[Any]:
        """The decoder with its hidden states left as OrtValues on `hidden_device`; the rest as NumPy."""
        session = self._sessions[DECODER]
        binding = session.io_binding()
        for name, value in feeds.items():
            binding.bind_cpu_input(name, value)
        device, device_id = self.hidden_device
        for name in self._decoder_outputs:
            if name.startswith("hidden"):
                binding.bind_output(name, device, device_id)
            else:
                binding.bind_output(name, "cpu")
        session.run_with_iobinding(binding)
        values = zip(self._decoder_outputs, binding.get_outputs(), strict=True)
        return [value if name.startswith("hidden") else value.numpy() for name, value in values]

    def _points(self, tokens: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts3d, conf = self._sessions[POINT_HEAD].run(None, {"tokens": tokens, "hidden": hidden})
        return pts3d, conf

    def _points_bound(self, tokens: np.ndarray, hidden: Any) -> tuple[np.ndarray, np.ndarray]:
        session = self._sessions[POINT_HEAD]
        binding = session.io_binding()
        binding.bind_cpu_input("tokens", tokens)
        binding.bind_ortvalue_input("hidden", hidden)
        binding.bind_output("pts3d", "cpu")
        binding.bind_output("conf", "cpu")
        session.run_with_iobinding(binding)
        pts3d, conf = binding.copy_outputs_to_cpu()
        return pts3d, conf
