"""Verify exported graphs against the PyTorch reference on the bundled sample pair.

The graphs are chained exactly as the runtime chains them (encoder -> decoder -> point
head, poses through `vista_edge.pose_head`), so the reported error is what a user sees.
Error = max|onnx - torch| / max|torch| per output group; tokens also report the worst
per-token cosine similarity.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from export.model import STA
from export.samples import sample_pair
from vista_edge.contract import DECODER, ENCODER, POINT_HEAD
from vista_edge.pose_head import pose_from_outputs
from vista_edge.preprocess import normalize

# Tolerance per precision and output group (relative max error; "tokens_cosine" is a minimum).
TOLERANCES: Mapping[str, Mapping[str, float]] = {
    "fp32": {"tokens": 2e-5, "pose": 2e-5, "maps": 1e-4, "tokens_cosine": 0.99999},
    "fp16": {"tokens": 2e-2, "pose": 5e-2, "maps": 5e-2, "tokens_cosine": 0.999},
    "int8": {"tokens": 1e-1, "pose": 2e-1, "maps": 2e-1, "tokens_cosine": 0.999},
}
GROUPS = {
    "tokens": ("tokens_i", "tokens_j"),
    "pose": ("rot9_ij", "t_ij", "conf_ij", "rot9_ji", "t_ji", "conf_ji", "pose_ij", "pose_ji"),
    "maps": ("pts3d_i", "conf_i", "pts3d_j", "conf_j"),
}


@dataclass(frozen=True)
class VerifyReport:
    precision: str
    errors: Mapping[str, float]
    tokens_cosine: float

    @property
    def group_errors(self) -> dict[str, float]:
        return {group: max(self.errors[name] for name in names) for group, names in GROUPS.items()}

    def failures(self) -> list[str]:
        limits = TOLERANCES[self.precision]
        failed = [f"{g} {e:.2e} > {limits[g]:.0e}" for g, e in self.group_errors.items() if not e <= limits[g]]
        if not self.tokens_cosine >= limits["tokens_cosine"]:
            failed.append(f"tokens cosine {self.tokens_cosine:.6f} < {limits['tokens_cosine']}")
        return failed

    def summary(self) -> str:
        parts = [f"{g} {e:.1e}" for g, e in self.group_errors.items()]
        return f"{self.precision}: " + ", ".join(parts) + f", tokens cosine {self.tokens_cosine:.6f}"

    def to_json(self) -> dict:
        return {
            "errors": dict(self.errors),
            "tokens_cosine": self.tokens_cosine,
            "tolerances": dict(TOLERANCES[self.precision]),
        }


def _pair_outputs(encode, decode, points, image_i: np.ndarray, image_j: np.ndarray) -> dict[str, np.ndarray]:
    tokens_i, tokens_j = encode(image_i), encode(image_j)
    rot9_ij, t_ij, conf_ij, hidden_ij, rot9_ji, t_ji, conf_ji, hidden_ji = decode(tokens_i, tokens_j)
    pts3d_i, conf_i = points(tokens_i, hidden_ij)
    pts3d_j, conf_j = points(tokens_j, hidden_ji)
    return {
        "tokens_i": tokens_i, "tokens_j": tokens_j,
        "rot9_ij": rot9_ij, "t_ij": t_ij, "conf_ij": conf_ij, "rot9_ji": rot9_ji, "t_ji": t_ji, "conf_ji": conf_ji,
        "pose_ij": pose_from_outputs(rot9_ij[0], t_ij[0]), "pose_ji": pose_from_outputs(rot9_ji[0], t_ji[0]),
        "pts3d_i": pts3d_i, "conf_i": conf_i, "pts3d_j": pts3d_j, "conf_j": conf_j,
    }  # fmt: skip


def torch_reference(model: STA, image_i: np.ndarray, image_j: np.ndarray) -> dict[str, np.ndarray]:
    """The PyTorch model's outputs for one pair of normalised images, as NumPy arrays."""

    def encode(image: np.ndarray) -> np.ndarray:
        return model.encode(torch.from_numpy(image)).numpy()

    def decode(tokens_i: np.ndarray, tokens_j: np.ndarray) -> tuple[np.ndarray, ...]:
        out = model.decode(torch.from_numpy(tokens_i), torch.from_numpy(tokens_j))
        fields = (out.rot9_ij, out.t_ij, out.conf_ij, out.hidden_ij, out.rot9_ji, out.t_ji, out.conf_ji, out.hidden_ji)
        return tuple(f.numpy() for f in fields)

    def points(tokens: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts3d, conf = model.points(torch.from_numpy(tokens), torch.from_numpy(hidden))
        return pts3d[0].numpy(), conf[0].numpy()

    with torch.no_grad():
        return _pair_outputs(encode, decode, points, image_i, image_j)


def onnx_outputs(graphs: Mapping[str, Path], image_i: np.ndarray, image_j: np.ndarray) -> dict[str, np.ndarray]:
    """The same outputs through onnxruntime (CPU), graphs chained as the runtime does."""
    sessions = {
        role: ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]) for role, path in graphs.items()
    }
    return _pair_outputs(
        lambda image: sessions[ENCODER].run(None, {"image": image})[0],
        lambda ti, tj: tuple(sessions[DECODER].run(None, {"tokens_i": ti, "tokens_j": tj})),
        lambda tokens, hidden: tuple(sessions[POINT_HEAD].run(None, {"tokens": tokens, "hidden": hidden})),
        image_i,
        image_j,
    )


def sample_inputs() -> tuple[np.ndarray, np.ndarray]:
    view_i, view_j = sample_pair()
    return normalize(view_i), normalize(view_j)


def relative_error(value: np.ndarray, reference: np.ndarray) -> float:
    scale = float(np.abs(reference).max())
    return float(np.abs(np.asarray(value, np.float64) - reference).max() / (scale if scale > 0 else 1.0))


def token_cosine(value: np.ndarray, reference: np.ndarray) -> float:
    """Worst per-token cosine similarity between two (..., C) token arrays."""
    value, reference = np.asarray(value, np.float64), np.asarray(reference, np.float64)
    dots = (value * reference).sum(-1)
    return float((dots / (np.linalg.norm(value, axis=-1) * np.linalg.norm(reference, axis=-1))).min())


def compare(precision: str, outputs: Mapping[str, np.ndarray], reference: Mapping[str, np.ndarray]) -> VerifyReport:
    errors = {name: relative_error(outputs[name], reference[name]) for names in GROUPS.values() for name in names}
    cosine = min(token_cosine(outputs[n], reference[n]) for n in GROUPS["tokens"])
    return VerifyReport(precision, errors, cosine)
