"""OnnxFrontend against the official implementation on fixture A (exported at test time, CPU).

fp32 must meet the issue's tolerances (tokens/poses 2e-5, maps and K 1e-4, max|diff|/max|ref|);
fp16 and int8 are held to the looser tolerances their export verification uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_A
from PIL import Image
from sta_weights import fixture_a_checkpoint

from export.cli import main
from export.verify import TOLERANCES, token_cosine
from runtime.onnx.frontend import OnnxFrontend
from vista_edge.frontend import PairResult
from vista_edge.intrinsics import estimate_shared_intrinsics


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fixture_a_checkpoint(tmp_path_factory.mktemp("fixture_a") / "checkpoint.pth")


@pytest.fixture(scope="module")
def official() -> dict[str, np.ndarray]:
    return dict(np.load(TINY_A / "outputs.npz"))


def _export(checkpoint: Path, precision: str) -> Path:
    out = checkpoint.parent / precision
    if not (out / "manifest.json").exists():
        assert main([str(checkpoint), "-o", str(out), "--precision", precision]) == 0
    return out


def _view(name: str) -> np.ndarray:
    return np.asarray(Image.open(TINY_A / name).convert("RGB"))


def _run_pair(model_dir: Path, **kwargs) -> tuple[np.ndarray, np.ndarray, PairResult]:
    frontend = OnnxFrontend(model_dir, providers=["CPUExecutionProvider"])
    view_i, view_j = frontend.encode(_view("image1.png")), frontend.encode(_view("image2.png"))
    return view_i.tokens, view_j.tokens, frontend.associate(view_i, view_j, **kwargs)


def _rel(value: np.ndarray | float, reference: np.ndarray) -> float:
    return float(np.abs(np.asarray(value, np.float64) - reference).max() / np.abs(reference).max())


def _errors(tokens_i, tokens_j, pair: PairResult, out: dict) -> dict[str, float]:
    K = estimate_shared_intrinsics(pair.pts3d_i, pair.conf_i, pair.pts3d_j, pair.conf_j)
    return {
        "tokens_i": _rel(tokens_i, out["enc_feat_i"]),
        "tokens_j": _rel(tokens_j, out["enc_feat_j"]),
        "pose_ij": _rel(pair.pose_ij, out["pose_ij"][0]),
        "pose_ji": _rel(pair.pose_ji, out["pose_ji"][0]),
        "conf_ij": _rel(pair.conf_ij, out["pose_conf_ij"]),
        "conf_ji": _rel(pair.conf_ji, out["pose_conf_ji"]),
        "pts3d_i": _rel(pair.pts3d_i, out["pts3d_i"]),
        "pts3d_j": _rel(pair.pts3d_j, out["pts3d_j"]),
        "conf_i": _rel(pair.conf_i, out["conf_i"]),
        "conf_j": _rel(pair.conf_j, out["conf_j"]),
        "K": _rel(K, out["K_shared"]),
    }


def test_fp32_parity_with_official(checkpoint: Path, official: dict) -> None:
    tokens_i, tokens_j, pair = _run_pair(_export(checkpoint, "fp32"))
    errors = _errors(tokens_i, tokens_j, pair, official)
    for name in ("tokens_i", "tokens_j", "pose_ij", "pose_ji", "conf_ij", "conf_ji"):
        assert errors[name] <= 2e-5, (name, errors[name])
    for name in ("pts3d_i", "pts3d_j", "conf_i", "conf_j", "K"):
        assert errors[name] <= 1e-4, (name, errors[name])
    assert pair.pose_ij.dtype == np.float64 and pair.pts3d_i.dtype == np.float32


@pytest.mark.slow  # converts and runs the full-size network twice; CI runs it
@pytest.mark.parametrize("precision", ["fp16", "int8"])
def test_reduced_precision_stays_close_to_official(checkpoint: Path, official: dict, precision: str) -> None:
    tokens_i, tokens_j, pair = _run_pair(_export(checkpoint, precision))
    errors = _errors(tokens_i, tokens_j, pair, official)
    limits = TOLERANCES[precision]
    assert max(errors["tokens_i"], errors["tokens_j"]) <= limits["tokens"]
    assert token_cosine(tokens_i, official["enc_feat_i"]) >= limits["tokens_cosine"]
    assert max(errors[n] for n in ("pose_ij", "pose_ji", "conf_ij", "conf_ji")) <= limits["pose"]
    assert max(errors[n] for n in ("pts3d_i", "pts3d_j", "conf_i", "conf_j")) <= limits["maps"]


def test_rejected_pair_skips_the_point_head(checkpoint: Path, official: dict) -> None:
    model_dir = _export(checkpoint, "fp32")
    conf_ij = float(official["pose_conf_ij"][0])  # 0.7643
    _, _, kept = _run_pair(model_dir, min_pose_conf=conf_ij - 0.01)
    _, _, skipped = _run_pair(model_dir, min_pose_conf=conf_ij + 0.01)
    assert kept.has_points and not skipped.has_points
    assert skipped.pts3d_i is None and skipped.conf_j is None
    np.testing.assert_array_equal(skipped.pose_ij, kept.pose_ij)
    assert skipped.conf_ji == kept.conf_ji
