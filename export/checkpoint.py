"""Load every checkpoint form users hold into a strictly matching `STA`.

Accepted: `{'model': state_dict, ...}` (training checkpoints also carry optimizer, scaler,
an argparse Namespace `args`, epoch), or a bare state dict, saved as .pth or .pt. The
file is read with `weights_only=True` (no arbitrary code runs) with argparse.Namespace
allowed; `trust_pickle=True` falls back to full unpickling for files with other objects.
The key match is strict, including the keys inference never uses, so a checkpoint that
loads here is the official network and nothing else.
"""

from __future__ import annotations

import argparse
import pickle
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch

from export.config import STAConfig, apply_overrides, infer_config
from export.model import STA
from vista_edge.contract import sha256_file
from vista_edge.errors import CheckpointError

_SHOWN_KEYS = 3
_ZIP_MAGIC = b"PK"  # torch.save's default zip container (maybe truncated: checked when read)
_PICKLE_PROTO = b"\x80"  # first byte of a pickle (protocol >= 2), i.e. of the legacy torch.save format
_ALIASES = {
    f"downstream_head_pts.dpt.scratch.layer_rn.{i}.weight": f"downstream_head_pts.dpt.scratch.layer{i + 1}_rn.weight"
    for i in range(4)
}


@dataclass(frozen=True)
class LoadedCheckpoint:
    model: STA
    config: STAConfig
    sha256: str
    source: str


def _read(path: Path, trust_pickle: bool) -> object:
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} does not exist; pass the path to frontend_sta_weights.pth")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} is not a file; pass the .pth file itself")
    with open(path, "rb") as stream:
        head = stream.read(2)
    if not head.startswith((_ZIP_MAGIC, _PICKLE_PROTO)):
        raise CheckpointError(
            f"{path} is not a PyTorch checkpoint (neither torch.save zip nor pickle); pass a .pth/.pt file"
        )
    try:
        if trust_pickle:
            return torch.load(path, map_location="cpu", weights_only=False)
        with torch.serialization.safe_globals([argparse.Namespace]):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "Weights only load failed" in str(err):
            raise CheckpointError(
                f"{path} holds Python objects besides tensors; if you trust the file, rerun with --trust-pickle"
            ) from None
        raise CheckpointError(f"{path} is not a PyTorch checkpoint (unpickling failed); pass a .pth/.pt file") from None
    except Exception as err:  # torch.load raises arbitrary types (KeyError, RuntimeError, ...) on corrupt bytes
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise CheckpointError(
            f"{path} is not a readable PyTorch checkpoint ({reason}); is it truncated? download it again"
        ) from None


def _state_dict(content: object, path: Path) -> tuple[Mapping[str, torch.Tensor], Mapping[str, object]]:
    """-> (state dict, config overrides stored in the checkpoint)."""
    if not isinstance(content, Mapping):
        raise CheckpointError(f"{path} holds a {type(content).__name__}, not a state dict or {{'model': ...}} dict")
    config = content.get("config", {})
    if not isinstance(config, Mapping):
        config = {}
    state = content.get("model", content)
    if not isinstance(state, Mapping):
        raise CheckpointError(f"{path}: 'model' is a {type(state).__name__}, expected a state dict of tensors")
    if "model" not in content and not any(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path} has neither a 'model' entry nor tensors; keys: {', '.join(list(state)[:5])}")
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: entry {key!r} is a {type(value).__name__}, not a tensor")
        if not value.is_floating_point():
            raise CheckpointError(f"{path}: tensor {key!r} has dtype {value.dtype}, expected floating point weights")
    return state, config


def _names(keys: list[str]) -> str:
    shown = ", ".join(keys[:_SHOWN_KEYS])
    return shown + (", ..." if len(keys) > _SHOWN_KEYS else "")


def _check_match(
    state: Mapping[str, torch.Tensor], expected: Mapping[str, torch.Tensor], path: Path, overridden: str = ""
) -> None:
    """Keys and shapes must match exactly; with `overridden` (the user's --override values) a
    mismatch blames those values, since the checkpoint alone was consistent."""
    blame = (
        f"the checkpoint does not match --override {overridden}: drop or correct it"
        if overridden
        else "not a ViSTA STA checkpoint"
    )
    missing = [k for k in expected if k not in state]
    if missing:
        raise CheckpointError(f"{path}: {len(missing)} STA keys missing ({_names(missing)}); {blame}")
    unexpected = [k for k in state if k not in expected]
    if unexpected:
        raise CheckpointError(f"{path}: {len(unexpected)} unexpected keys ({_names(unexpected)}); {blame}")
    wrong = [k for k in expected if tuple(state[k].shape) != tuple(expected[k].shape)]
    if wrong:
        key = wrong[0]
        raise CheckpointError(
            f"{path}: {len(wrong)} tensors have the wrong shape, e.g. {key} is {tuple(state[key].shape)} "
            f"but the inferred config needs {tuple(expected[key].shape)}; check --override values"
        )
    for alias, target in _ALIASES.items():
        if not torch.equal(state[alias], state[target]):
            raise CheckpointError(f"{path}: {alias} differs from {target} (they are one tensor); the file is corrupt")


def build_model(
    state: Mapping[str, torch.Tensor],
    overrides: Mapping[str, object] | None = None,
    where: str = "checkpoint",
    stored_config: Mapping[str, object] | None = None,
) -> tuple[STA, STAConfig]:
    """Infer the config from `state`, apply the checkpoint's stored config then the user's
    overrides, load strictly; returns the model in eval mode."""
    config = infer_config({k: tuple(v.shape) for k, v in state.items()})
    config = apply_overrides(config, stored_config or {}, "checkpoint config", strict=False)
    config = apply_overrides(config, overrides or {}, "--override", strict=True)
    model = STA(config)
    overridden = " ".join(f"{key}={value}" for key, value in (overrides or {}).items())
    _check_match(state, model.state_dict(), Path(where), overridden)
    model.load_state_dict({k: v.float() for k, v in state.items()}, strict=True)
    return model.eval(), config


def load_checkpoint(
    path: Path | str, overrides: Mapping[str, object] | None = None, *, trust_pickle: bool = False
) -> LoadedCheckpoint:
    """Read `path` and return the official network it holds. Errors are one-line CheckpointErrors."""
    path = Path(path)
    state, stored_config = _state_dict(_read(path, trust_pickle), path)
    model, config = build_model(state, overrides, str(path), stored_config)
    return LoadedCheckpoint(model=model, config=config, sha256=sha256_file(path), source=path.name)
