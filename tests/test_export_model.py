"""The PyTorch STA against the official implementation (fixture A), config inference, RoPE properties."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import FIXTURES, TINY_A
from hypothesis import given, settings
from hypothesis import strategies as st
from sta_weights import fixture_a_state_dict

from export.checkpoint import build_model
from export.config import STAConfig, infer_config
from export.model import STA
from export.rope import RoPE2D, grid_positions


def _read_tsv(path) -> dict[str, tuple[int, ...]]:
    shapes = {}
    for line in path.read_text().splitlines():
        if line and not line.startswith("#"):
            name, shape, _ = line.split("\t")
            shapes[name] = tuple(int(d) for d in shape.split(",")) if shape else ()
    return shapes


def _rel(value: torch.Tensor, reference: np.ndarray) -> float:
    return float(np.abs(value.numpy() - reference).max() / np.abs(reference).max())


@pytest.fixture(scope="module")
def fixture_a() -> tuple[STA, dict, dict]:
    model, _ = build_model(fixture_a_state_dict())
    return model, dict(np.load(TINY_A / "inputs.npz")), dict(np.load(TINY_A / "outputs.npz"))


def test_full_size_layout_matches_the_official_state_dict() -> None:
    """665 keys with the official names, order and shapes, and the config inferred back from them."""
    official = _read_tsv(FIXTURES / "sta_full_state_dict.tsv")
    assert len(official) == 665
    with torch.device("meta"):
        model = STA(STAConfig())
    ours = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert list(ours.items()) == list(official.items())
    unique = sum(p.numel() for p in model.parameters())
    assert unique == 438_455_505
    config = infer_config(official)
    assert config == STAConfig()
    assert (config.enc_num_heads, config.dec_num_heads, config.dpt_hooks) == (16, 12, (0, 7, 10, 13))


def test_fixture_config_is_inferred() -> None:
    config = infer_config(_read_tsv(TINY_A / "manifest.tsv"))
    assert (config.enc_embed_dim, config.enc_depth, config.dec_embed_dim, config.dec_depth) == (128, 2, 128, 10)
    assert config.dpt_hooks == (0, 6, 8, 11)
    assert (config.feature_dim, config.layer_dims, config.last_dim) == (256, (96, 192, 384, 768), 128)


def test_matches_official_outputs(fixture_a: tuple[STA, dict, dict]) -> None:
    model, inputs, out = fixture_a
    with torch.no_grad():
        tokens_i = model.encode(torch.from_numpy(inputs["img_i"]))
        tokens_j = model.encode(torch.from_numpy(inputs["img_j"]))
        decoded = model.decode(tokens_i, tokens_j)
        pts3d_i, conf_i = model.points(tokens_i, decoded.hidden_ij)
        pts3d_j, conf_j = model.points(tokens_j, decoded.hidden_ji)
    assert _rel(tokens_i, out["enc_feat_i"]) <= 2e-5 and _rel(tokens_j, out["enc_feat_j"]) <= 2e-5
    for stream in ("ij", "ji"):
        assert _rel(getattr(decoded, f"rot9_{stream}"), out[f"pose_rot9_{stream}"]) <= 2e-5
        assert _rel(getattr(decoded, f"t_{stream}"), out[f"pose_t_{stream}"]) <= 2e-5
        assert _rel(getattr(decoded, f"conf_{stream}"), out[f"pose_conf_{stream}"]) <= 2e-5
    hooks = [h - 1 for h in model.config.dpt_hooks[1:]]  # decoder-list entries hooked by the DPT
    assert _rel(decoded.hidden_ij[0], out["dec_all_ij"][hooks, 1:]) <= 2e-5
    assert _rel(decoded.hidden_ji[0], out["dec_all_ji"][hooks, 1:]) <= 2e-5
    for name, value in (("pts3d_i", pts3d_i), ("conf_i", conf_i), ("pts3d_j", pts3d_j), ("conf_j", conf_j)):
        assert _rel(value[0], out[name]) <= 1e-4, name


def test_grid_positions_are_row_major_with_pose_token_first() -> None:
    positions = grid_positions(with_pose_token=True)
    assert positions.shape == (197, 2) and positions.dtype == torch.int64
    assert positions[0].tolist() == [-1, -1]
    assert positions[1 + 14 * 3 + 5].tolist() == [3, 5]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), shift_y=st.integers(-5, 5), shift_x=st.integers(-5, 5))
def test_rope_scores_depend_only_on_position_difference(seed: int, shift_y: int, shift_x: int) -> None:
    """<R(p) q, R(p') k> is a function of p - p' (the point of rotary embeddings), and norms are kept."""
    generator = torch.Generator().manual_seed(seed)
    q, k = torch.randn(2, 1, 1, 1, 64, generator=generator, dtype=torch.float64)
    base = torch.tensor([[2, 3], [7, 1]])
    shifted = base + torch.tensor([shift_y, shift_x])
    scores = []
    for positions in (base, shifted):
        rope = RoPE2D(positions).double()
        rq, rk = rope(q.expand(1, 1, 2, 64)), rope(k.expand(1, 1, 2, 64))
        torch.testing.assert_close(rq.norm(dim=-1), q.norm(dim=-1).expand(1, 1, 2))
        scores.append(float((rq[0, 0, 0] * rk[0, 0, 1]).sum()))
    # the angle tables are float32 (the official numerics): a score moves by float32 rounding times |q||k|
    tolerance = 1e-6 * float(q.norm() * k.norm())
    assert scores[0] == pytest.approx(scores[1], rel=1e-5, abs=tolerance)
