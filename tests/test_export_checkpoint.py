"""Every checkpoint form users hold loads strictly; every malformed one is a one-line CheckpointError."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
import torch

from export.checkpoint import load_checkpoint
from export.tiny import TINY_CONFIG, tiny_state_dict
from vista_edge.errors import CheckpointError, ConfigError


@pytest.fixture(scope="module")
def state() -> dict[str, torch.Tensor]:
    return tiny_state_dict(seed=5)


def _save(path: Path, content: object) -> Path:
    torch.save(content, path)
    return path


def _assert_loaded(path: Path, state: dict[str, torch.Tensor]) -> None:
    loaded = load_checkpoint(path)
    assert loaded.config == TINY_CONFIG
    for name, value in loaded.model.state_dict().items():
        assert torch.equal(value, state[name]), name
    assert len(loaded.sha256) == 64


def test_bare_state_dict_pt(tmp_path: Path, state: dict) -> None:
    _assert_loaded(_save(tmp_path / "weights.pt", state), state)


def test_training_checkpoint_with_namespace_args(tmp_path: Path, state: dict) -> None:
    content = {
        "model": state,
        "optimizer": {"state": {}, "param_groups": [{"lr": 1e-4, "params": [0, 1]}]},
        "scaler": {"scale": 65536.0, "growth_factor": 2.0},
        "args": argparse.Namespace(model="STA(...)", lr=1e-4, epochs=10, conf_mode=("exp", 0, 1)),
        "epoch": 7,
        "best_so_far": 0.25,
    }
    _assert_loaded(_save(tmp_path / "checkpoint-last.pth", content), state)


def test_stored_config_and_overrides_must_agree_with_shapes(tmp_path: Path, state: dict) -> None:
    path = _save(
        tmp_path / "c.pth", {"model": state, "config": {"enc_embed_dim": 64, "enc_num_heads": 1, "img_size": 224}}
    )
    assert load_checkpoint(path).config == TINY_CONFIG
    with pytest.raises(CheckpointError, match="enc_num_heads=2 but the width 64 needs 1 heads"):
        load_checkpoint(_save(tmp_path / "h.pth", {"model": state, "config": {"enc_num_heads": 2}}))
    with pytest.raises(CheckpointError, match=r"unexpected keys .*dec_block\.3"):
        load_checkpoint(path, {"dec_depth": 3})
    with pytest.raises(ConfigError, match="unknown --override key 'dec_dpth'"):
        load_checkpoint(path, {"dec_dpth": 3})


def _without(state: dict, prefix: str) -> dict:
    return {k: v for k, v in state.items() if not k.startswith(prefix)}


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda s: _without(s, "enc_norm."), r"2 STA keys missing \(enc_norm.weight, enc_norm.bias\)"),
        (lambda s: _without(s, "downstream_head_pts.dpt.scratch.refinenet4.resConfUnit1."), "4 STA keys missing"),
        (lambda s: _without(s, "downstream_head_pts.dpt.scratch.layer_rn."), "4 STA keys missing"),
        (lambda s: {**s, "extra.weight": torch.zeros(3)}, r"1 unexpected keys \(extra.weight\)"),
        (lambda s: {**s, "head_pose_s.fc_t.bias": torch.zeros(4)}, "wrong shape, e.g. head_pose_s.fc_t.bias is"),
        (lambda s: {**s, "dec_norm.bias": torch.zeros(64, dtype=torch.int64)}, "dtype torch.int64"),
        (
            lambda s: {**s, "downstream_head_pts.dpt.scratch.layer_rn.0.weight": torch.zeros(32, 8, 3, 3)},
            "differs from downstream_head_pts.dpt.scratch.layer1_rn.weight",
        ),
    ],
)
def test_mismatching_state_dict(tmp_path: Path, state: dict, mutate, message: str) -> None:
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(_save(tmp_path / "bad.pth", {"model": mutate(dict(state))}))


def test_unreadable_files(tmp_path: Path, state: dict) -> None:
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pth")
    with pytest.raises(CheckpointError, match="is not a file"):
        load_checkpoint(tmp_path)
    (tmp_path / "text.pth").write_text("hello, I am not a checkpoint\n")
    with pytest.raises(CheckpointError, match=r"not a .*PyTorch checkpoint"):
        load_checkpoint(tmp_path / "text.pth")
    good = _save(tmp_path / "good.pth", state).read_bytes()
    (tmp_path / "cut.pth").write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(tmp_path / "cut.pth")
    with pytest.raises(CheckpointError, match="holds a list"):
        load_checkpoint(_save(tmp_path / "list.pth", [1, 2]))
    with pytest.raises(CheckpointError, match="'model' is a str"):
        load_checkpoint(_save(tmp_path / "str.pth", {"model": "weights"}))


class _Custom:
    """A pickled object that is not allowed by weights_only loading."""


def test_foreign_objects_need_trust(tmp_path: Path, state: dict) -> None:
    path = _save(tmp_path / "custom.pth", {"model": state, "extra": _Custom()})
    with pytest.raises(CheckpointError, match="--trust-pickle"):
        load_checkpoint(path)
    assert load_checkpoint(path, trust_pickle=True).config == TINY_CONFIG
