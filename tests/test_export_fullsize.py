"""Full-size export: the official 665-key layout (random weights from the shared manifest) through
strict loading, fp32 ONNX export and verification of onnxruntime against PyTorch on one pair."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest
import torch
from conftest import FIXTURES
from sta_weights import manifest_weights

from export.checkpoint import build_model
from export.config import STAConfig
from export.pipeline import ExportRequest, export_model
from runtime.onnx.frontend import OnnxFrontend

FULL_SEED = 0


@pytest.mark.slow
def test_full_size_fp32_export_matches_torch(tmp_path: Path) -> None:
    weights, digest = manifest_weights(FIXTURES / "sta_full_state_dict.tsv", FULL_SEED)
    assert len(weights) == 665
    state = {name: torch.from_numpy(value) for name, value in weights.items()}
    del weights
    model, config = build_model(state)
    del state
    gc.collect()
    assert config == STAConfig()
    lines: list[str] = []
    result = export_model(model, digest, ExportRequest(tmp_path, "fp32"), progress=lines.append)
    del model
    gc.collect()
    assert not result.report.failures(), result.report.summary()
    assert result.report.group_errors["tokens"] <= 2e-5 and result.report.group_errors["maps"] <= 1e-4
    assert any(line.startswith("verify against PyTorch") for line in lines)
    frontend = OnnxFrontend(tmp_path, check_hashes=False)
    assert frontend.manifest.model_config["enc_depth"] == 24 and frontend.token_shape == (1, 196, 1024)
    assert (tmp_path / "encoder.onnx").stat().st_size > 1_000_000_000
