"""A tiny STA with seeded weights: the bundled default model and the tests' fixture.

Same architecture as the official network, narrowed (widths 64 -> one head, 2 encoder
and 4 decoder blocks, a slim DPT), so `models/tiny/` is a few MB and exports in seconds.
Weights come from one NumPy generator in state-dict order, scaled like a trained network's
activations (fan-in scaling, LayerNorm near identity) with output biases that give
positive depths and confidences around the 4.2 point threshold. Generation uses only
IEEE-exact NumPy operations after the draws, so a seed reproduces the same bytes.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import torch

from export.config import STAConfig
from export.model import STA

TINY_CONFIG = STAConfig(
    enc_embed_dim=64,
    enc_depth=2,
    dec_embed_dim=64,
    dec_depth=4,
    feature_dim=32,
    layer_dims=(8, 16, 32, 64),
    last_dim=16,
    pose_hidden_dim=64,
)
DEFAULT_SEED = 0

_DPT_OUT = "downstream_head_pts.dpt.head.4."
_POSE_CONF = "head_pose_s.fc_conf.0."
_CONV_TRANSPOSE = (
    "downstream_head_pts.dpt.act_postprocess.0.1.weight",
    "downstream_head_pts.dpt.act_postprocess.1.1.weight",
)
_ALIAS = "downstream_head_pts.dpt.scratch.layer_rn."
# Last DPT conv rows (x, y, z, conf-logit): gains keep x/y spread moderate and z in front of the camera.
_DPT_OUT_GAIN = np.array([0.3, 0.3, 0.1, 0.35])
_DPT_OUT_SHIFT = np.array([0.0, 0.0, 2.0, 1.35])
_POSE_CONF_SHIFT = 1.0


def _is_norm(name: str) -> bool:
    module = name.rsplit(".", 1)[0].rsplit(".", 1)[-1]
    return module in {"norm1", "norm2", "norm3", "norm_y", "enc_norm", "dec_norm"}


def _value(name: str, shape: tuple[int, ...], z: np.ndarray) -> np.ndarray:
    """float64 value of one tensor from its standard-normal draws `z`."""
    if name == "init_pose_token":
        return z
    if _is_norm(name):
        return 1.0 + 0.1 * z if name.endswith(".weight") else 0.05 * z
    if name.endswith(".bias"):
        shift = (
            _DPT_OUT_SHIFT if name == _DPT_OUT + "bias" else _POSE_CONF_SHIFT if name == _POSE_CONF + "bias" else 0.0
        )
        return 0.02 * z + shift
    fan_in = shape[0] if name in _CONV_TRANSPOSE else math.prod(shape[1:])
    gain: float | np.ndarray = 1.0
    if name == _DPT_OUT + "weight":
        gain = _DPT_OUT_GAIN
    elif name == _POSE_CONF + "weight":
        gain = 0.5
    elif name.startswith("head_pose_s."):
        gain = math.sqrt(2.0)
    rows = z.reshape(shape[0], -1) * (np.broadcast_to(gain, (shape[0],)) / math.sqrt(fan_in))[:, None]
    if name in (_DPT_OUT + "weight", _POSE_CONF + "weight"):
        rows = rows - rows.mean(axis=1, keepdims=True)  # these read ReLU features that share a positive level
    return rows


def tiny_state_dict(seed: int = DEFAULT_SEED, config: STAConfig = TINY_CONFIG) -> dict[str, torch.Tensor]:
    """Seeded float32 weights for every state-dict key of `STA(config)`, alias keys as copies.

    Works for any config (the benchmark uses it for full-size random weights).
    """
    rng = np.random.default_rng(seed)
    with torch.device("meta"):
        shapes = {k: tuple(v.shape) for k, v in STA(config).state_dict().items()}
    state: dict[str, torch.Tensor] = {}
    for name, shape in shapes.items():
        if name.startswith(_ALIAS):
            continue
        z = rng.standard_normal(math.prod(shape))
        state[name] = torch.from_numpy(_value(name, shape, z).astype(np.float32).reshape(shape))
    for index in range(4):
        state[f"{_ALIAS}{index}.weight"] = state[f"downstream_head_pts.dpt.scratch.layer{index + 1}_rn.weight"].clone()
    return {name: state[name] for name in shapes}


def state_digest(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the little-endian float32 bytes of every tensor, in key order."""
    digest = hashlib.sha256()
    for tensor in state.values():
        digest.update(tensor.detach().numpy().astype("<f4").tobytes())
    return digest.hexdigest()
