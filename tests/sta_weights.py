"""Test-time access to the shared STA weight generator (`fixtures/make_weights.py`) and fixture A."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import numpy as np
import torch
from conftest import FIXTURES, TINY_A

FIXTURE_A_SEED = 1234
FIXTURE_A_SHA256 = "2288d58a2effbb698c6b234a2764b5b7719245c777bf92e0bb58456b60c10801"


def make_weights_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_weights", FIXTURES / "make_weights.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def manifest_weights(manifest: Path, seed: int) -> tuple[dict[str, np.ndarray], str]:
    """Regenerate the weights of a state-dict manifest; -> (weights, weights_sha256)."""
    generator = make_weights_module()
    rows = generator.read_manifest(str(manifest))
    weights = generator.make_weights(rows, seed)
    return weights, generator.weights_sha256(weights, rows)


def fixture_a_state_dict() -> dict[str, torch.Tensor]:
    weights, digest = manifest_weights(TINY_A / "manifest.tsv", FIXTURE_A_SEED)
    if digest != FIXTURE_A_SHA256:
        raise RuntimeError(f"fixture A weights regenerated with sha256 {digest}, expected {FIXTURE_A_SHA256}")
    return {name: torch.from_numpy(value) for name, value in weights.items()}


def fixture_a_checkpoint(path: Path) -> Path:
    """Write fixture A as an official-style checkpoint: {'model': state dict, 'config': kwargs}."""
    config = json.loads((TINY_A / "config.json").read_text())
    torch.save({"model": fixture_a_state_dict(), "config": config}, path)
    return path
