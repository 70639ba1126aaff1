"""`OnnxFrontend`: the STA network on onnxruntime, implementing `vista_edge.frontend.Frontend`.

Everything about the graphs (files, tensor names, widths) comes from the export folder's
manifest. The encoder runs once per view (the caller caches the `EncodedView`); a pair
runs the decoder with both pose streams, and the point head only when the pair is kept,
as the official pipeline skips it for rejected loop candidates. Never imports torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from runtime.sessions import create_session, resolve_providers
from vista_edge.contract import DECODER, ENCODER, NUM_TOKENS, POINT_HEAD, Manifest, read_manifest
from vista_edge.errors import InputError
from vista_edge.frontend import IMAGE_SIZE, EncodedView, PairResult
from vista_edge.pose_head import pose_from_outputs
from vista_edge.preprocess import normalize


class OnnxFrontend:
    """Load an export folder: `OnnxFrontend("model_dir", providers=["CPUExecutionProvider"])`.

    `providers` takes ORT names or cpu/cuda/tensorrt, in order of preference; None tries
    TensorRT, CUDA, then CPU. `check_hashes` re-hashes each graph against the manifest.
    """

    def __init__(
        self,
        model_dir: str | Path,
        providers: Sequence[str] | None = None,
        *,
        check_hashes: bool = True,
        threads: int | None = None,
    ) -> None:
        self.model_dir = Path(model_dir)
        self.manifest: Manifest = read_manifest(self.model_dir)
        self.providers = resolve_providers(providers)
        self._sessions = {
            role: create_session(
                self.model_dir, self.manifest.graphs[role], self.providers, check_hash=check_hashes, threads=threads
            )
            for role in (ENCODER, DECODER, POINT_HEAD)
        }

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
        feeds = {"tokens_i": self._tokens(view_i, "view_i"), "tokens_j": self._tokens(view_j, "view_j")}
        rot9_ij, t_ij, conf_ij, hidden_ij, rot9_ji, t_ji, conf_ji, hidden_ji = self._sessions[DECODER].run(None, feeds)
        poses = {
            "pose_ij": pose_from_outputs(rot9_ij[0], t_ij[0]),
            "conf_ij": float(conf_ij[0]),
            "pose_ji": pose_from_outputs(rot9_ji[0], t_ji[0]),
            "conf_ji": float(conf_ji[0]),
        }
        if min_pose_conf is not None and poses["conf_ij"] < min_pose_conf:
            return PairResult(**poses)
        pts3d_i, conf_i = self._points(feeds["tokens_i"], hidden_ij)
        pts3d_j, conf_j = self._points(feeds["tokens_j"], hidden_ji)
        return PairResult(**poses, pts3d_i=pts3d_i, conf_i=conf_i, pts3d_j=pts3d_j, conf_j=conf_j)

    def _points(self, tokens: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts3d, conf = self._sessions[POINT_HEAD].run(None, {"tokens": tokens, "hidden": hidden})
        return pts3d, conf
