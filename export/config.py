"""STA network configuration, inferred from checkpoint tensor shapes.

Every width and depth is read from the state dict so one code path serves the official
checkpoint, the parity fixtures and the tiny bundled model. A `config` dict stored in the
checkpoint and explicit user overrides are applied on top and must agree with the shapes.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace

from vista_edge.errors import CheckpointError, ConfigError

HEAD_DIM = 64
PATCH_SIZE = 16
IMAGE_SIZE = 224
GRID = IMAGE_SIZE // PATCH_SIZE
NUM_TOKENS = GRID * GRID
MLP_RATIO = 4
LAYER_NORM_EPS = 1e-6
ROPE_BASE = 100.0

_DPT = "downstream_head_pts.dpt."
_ENC_BLOCK = re.compile(r"^enc_blocks\.(\d+)\.")
_DEC_BLOCK = re.compile(r"^dec_block\.(\d+)\.")


@dataclass(frozen=True)
class STAConfig:
    """Widths and depths of one STA network; heads are `dim // 64` as in the official code."""

    enc_embed_dim: int = 1024
    enc_depth: int = 24
    dec_embed_dim: int = 768
    dec_depth: int = 12
    feature_dim: int = 256
    layer_dims: tuple[int, int, int, int] = (96, 192, 384, 768)
    last_dim: int = 128
    pose_hidden_dim: int = 512

    def __post_init__(self) -> None:
        for name in ("enc_embed_dim", "dec_embed_dim"):
            dim = getattr(self, name)
            if dim <= 0 or dim % HEAD_DIM:
                raise CheckpointError(f"{name}={dim} is not a positive multiple of {HEAD_DIM}; fix the checkpoint")
        if self.enc_depth < 1 or self.dec_depth < 1:
            raise CheckpointError(
                f"depths must be >= 1, got enc {self.enc_depth} dec {self.dec_depth}; "
                "fix the checkpoint config or --override"
            )
        if len(self.layer_dims) != 4:
            raise CheckpointError(
                f"layer_dims needs 4 values, got {self.layer_dims}; fix the checkpoint config or --override"
            )

    @property
    def enc_num_heads(self) -> int:
        return self.enc_embed_dim // HEAD_DIM

    @property
    def dec_num_heads(self) -> int:
        return self.dec_embed_dim // HEAD_DIM

    @property
    def dpt_hooks(self) -> tuple[int, int, int, int]:
        """Indices into [encoder output] + decoder outputs, the official [0, 2L/4+1, 3L/4+1, L+1]."""
        depth = self.dec_depth
        return (0, 2 * depth // 4 + 1, 3 * depth // 4 + 1, depth + 1)

    def to_json(self) -> dict:
        data = asdict(self)
        data["layer_dims"] = list(self.layer_dims)
        data["enc_num_heads"] = self.enc_num_heads
        data["dec_num_heads"] = self.dec_num_heads
        return data


def _shape(shapes: Mapping[str, tuple[int, ...]], key: str) -> tuple[int, ...]:
    if key not in shapes:
        raise CheckpointError(f"cannot infer the model size: key {key!r} is missing; is this an STA checkpoint?")
    return shapes[key]


def _depth(shapes: Mapping[str, tuple[int, ...]], pattern: re.Pattern[str], what: str) -> int:
    indices = {int(m.group(1)) for key in shapes if (m := pattern.match(key))}
    if not indices:
        raise CheckpointError(f"the checkpoint has no {what} blocks; is this an STA checkpoint?")
    return max(indices) + 1


def infer_config(shapes: Mapping[str, tuple[int, ...]]) -> STAConfig:
    """Read every dimension from the tensor shapes of a state dict."""
    layer_dims = tuple(_shape(shapes, f"{_DPT}act_postprocess.{i}.0.weight")[0] for i in range(4))
    return STAConfig(
        enc_embed_dim=_shape(shapes, "patch_embed.proj.weight")[0],
        enc_depth=_depth(shapes, _ENC_BLOCK, "encoder"),
        dec_embed_dim=_shape(shapes, "decoder_embed.weight")[0],
        dec_depth=_depth(shapes, _DEC_BLOCK, "decoder"),
        feature_dim=_shape(shapes, f"{_DPT}scratch.layer1_rn.weight")[0],
        layer_dims=layer_dims,  # type: ignore[arg-type]
        last_dim=_shape(shapes, f"{_DPT}head.2.weight")[0],
        pose_hidden_dim=_shape(shapes, "head_pose_s.mlp.0.weight")[0],
    )


_OFFICIAL_ALIASES = {"enc_num_heads", "dec_num_heads"}


def apply_overrides(config: STAConfig, overrides: Mapping[str, object], source: str, *, strict: bool) -> STAConfig:
    """Apply `overrides` (a checkpoint's `config` dict, or user flags with `strict`) on top of `config`.

    A checkpoint's config dict carries unrelated keys (img_size, head type, ...), skipped;
    a user's unknown key is a typo and an error. Head counts are accepted only when they
    equal `dim // 64`, the only layout the checkpoint's fused projections allow.
    """
    known = {f.name for f in fields(STAConfig)}
    changes: dict[str, object] = {}
    for key, value in overrides.items():
        if key in _OFFICIAL_ALIASES:
            continue
        if key not in known:
            if strict:
                raise ConfigError(f"unknown {source} key {key!r}; use one of {', '.join(sorted(known))}")
            continue
        changes[key] = tuple(value) if key == "layer_dims" else value  # type: ignore[arg-type]
    try:
        updated = replace(config, **changes)
    except TypeError as err:
        raise CheckpointError(f"bad {source} value: {err}") from None
    for key in _OFFICIAL_ALIASES & overrides.keys():
        dim = updated.enc_embed_dim if key.startswith("enc") else updated.dec_embed_dim
        if int(overrides[key]) != dim // HEAD_DIM:  # type: ignore[call-overload]
            raise CheckpointError(
                f"{source} sets {key}={overrides[key]} but the width {dim} needs {dim // HEAD_DIM} heads "
                f"of {HEAD_DIM}; drop {key} or set it to {dim // HEAD_DIM}"
            )
    return updated
