"""The STA two-view network in PyTorch, layer for layer as the official one (OFFICIAL_FACTS §2).

Only the inference path is implemented, split the way the ONNX graphs are: `encode`
(image -> tokens), `decode` (two token sets -> raw pose outputs + the hidden states the
point head hooks) and `points` (one stream -> pointmap). The SVD that turns the raw
rotation 9-vector into a rotation is NOT here: it runs in NumPy (`vista_edge.pose_head`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from export.config import PATCH_SIZE, STAConfig
from export.dpt import PointHead
from export.layers import DecoderBlock, EncoderBlock, layer_norm
from export.rope import RoPE2D, grid_positions


class PatchEmbed(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, dim, PATCH_SIZE, stride=PATCH_SIZE)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.proj(image).flatten(2).transpose(1, 2)


class PoseHead(nn.Module):
    """Pose-token MLP -> raw rotation 9-vector, translation and sigmoid confidence."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
        )
        self.fc_t = nn.Linear(hidden, 3)
        self.fc_conf = nn.Sequential(nn.Linear(hidden, 1))
        self.fc_rot = nn.Linear(hidden, 9)

    def forward(self, pose_token: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        features = self.mlp(pose_token)
        return self.fc_rot(features), self.fc_t(features), torch.sigmoid(self.fc_conf(features))[..., 0]


@dataclass(frozen=True)
class DecoderOutput:
    """Raw outputs of both streams; `hidden_*` is (B, 3, 196, Cd), the decoder states the DPT hooks."""

    rot9_ij: torch.Tensor
    t_ij: torch.Tensor
    conf_ij: torch.Tensor
    rot9_ji: torch.Tensor
    t_ji: torch.Tensor
    conf_ji: torch.Tensor
    hidden_ij: torch.Tensor
    hidden_ji: torch.Tensor


class STA(nn.Module):
    """Symmetric two-view association network; attribute names equal the official state-dict prefixes."""

    def __init__(self, config: STAConfig) -> None:
        super().__init__()
        self.config = config
        enc_dim, dec_dim = config.enc_embed_dim, config.dec_embed_dim
        self.init_pose_token = nn.Parameter(torch.zeros(1, 1, dec_dim))
        self.patch_embed = PatchEmbed(enc_dim)
        self.enc_blocks = nn.ModuleList(EncoderBlock(enc_dim) for _ in range(config.enc_depth))
        self.enc_norm = layer_norm(enc_dim)  # in the checkpoint, unused: the encoder output is taken raw
        self.decoder_embed = nn.Linear(enc_dim, dec_dim)
        self.dec_block = nn.ModuleList(DecoderBlock(dec_dim) for _ in range(config.dec_depth))
        self.dec_norm = layer_norm(dec_dim)
        self.downstream_head_pts = PointHead(config)
        self.head_pose_s = PoseHead(dec_dim, config.pose_hidden_dim)
        self.rope_image = RoPE2D(grid_positions(with_pose_token=False))
        self.rope_with_pose = RoPE2D(grid_positions(with_pose_token=True))

    def encode(self, image: torch.Tensor) -> torch.Tensor:
        """Normalised (B, 3, 224, 224) -> encoder tokens (B, 196, Ce), without `enc_norm`."""
        x = self.patch_embed(image)
        for block in self.enc_blocks:
            x = block(x, self.rope_image)
        return x

    def decode(self, tokens_i: torch.Tensor, tokens_j: torch.Tensor) -> DecoderOutput:
        """Both streams through the one shared decoder stack, each layer reading the previous layer."""
        pose_token = self.init_pose_token.expand(tokens_i.shape[0], -1, -1)
        x = torch.cat([pose_token, self.decoder_embed(tokens_i)], dim=1)
        y = torch.cat([pose_token, self.decoder_embed(tokens_j)], dim=1)
        states_ij, states_ji = [x], [y]
        for block in self.dec_block:
            x, y = block(x, y, self.rope_with_pose), block(y, x, self.rope_with_pose)
            states_ij.append(x)
            states_ji.append(y)
        states_ij[-1] = self.dec_norm(states_ij[-1])
        states_ji[-1] = self.dec_norm(states_ji[-1])
        rot9_ij, t_ij, conf_ij = self.head_pose_s(states_ij[-1][:, 0])
        rot9_ji, t_ji, conf_ji = self.head_pose_s(states_ji[-1][:, 0])
        return DecoderOutput(
            rot9_ij, t_ij, conf_ij, rot9_ji, t_ji, conf_ji, self._hooked(states_ij), self._hooked(states_ji)
        )

    def _hooked(self, states: list[torch.Tensor]) -> torch.Tensor:
        """Decoder states at DPT hooks 1..3 (hook h is decoder list entry h - 1), pose token dropped."""
        return torch.stack([states[hook - 1][:, 1:] for hook in self.config.dpt_hooks[1:]], dim=1)

    def points(self, tokens: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One view's encoder tokens + its stream's hooked states -> pts3d (B,224,224,3), conf (B,224,224)."""
        hooked = [tokens, hidden[:, 0], hidden[:, 1], hidden[:, 2]]
        return self.downstream_head_pts(hooked)
