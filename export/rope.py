"""RoPE100 for the 14x14 token grid, with tables baked as constants.

The official RoPE2D looks positions up in a table sized by `positions.max()`, which no
exporter can trace; the grid is fixed at 224x224, so the cos/sin of every token angle is
computed once here (float32, angle = position * frequency, as the official code) and
stored in the module. Position -1 (the decoder's pose token) is a genuine negative angle.
"""

from __future__ import annotations

import torch
from torch import nn

from export.config import GRID, HEAD_DIM, ROPE_BASE


def grid_positions(with_pose_token: bool) -> torch.Tensor:
    """(N, 2) int64 positions (row y, column x), row-major; the pose token sits first at (-1, -1)."""
    rows, cols = torch.meshgrid(torch.arange(GRID), torch.arange(GRID), indexing="ij")
    positions = torch.stack([rows.reshape(-1), cols.reshape(-1)], dim=-1)
    if with_pose_token:
        positions = torch.cat([torch.full((1, 2), -1, dtype=torch.int64), positions], dim=0)
    return positions


def _angle_tables(positions: torch.Tensor, head_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """cos/sin of shape (N, head_dim) laid out to match the head vector: [y half | x half]."""
    quarter = head_dim // 4
    inv_freq = 1.0 / (ROPE_BASE ** (torch.arange(0, 2 * quarter, 2).float() / (2 * quarter)))
    halves = []
    for axis in (0, 1):
        angles = positions[:, axis].float()[:, None] * inv_freq[None, :]
        halves.append(torch.cat([angles, angles], dim=-1))
    angles = torch.cat(halves, dim=-1)
    return torch.cos(angles), torch.sin(angles)


class RoPE2D(nn.Module):
    """Rotates q or k (B, H, N, Dh) by fixed token positions; rotate-half pairing within each half."""

    def __init__(self, positions: torch.Tensor, head_dim: int = HEAD_DIM) -> None:
        super().__init__()
        cos, sin = _angle_tables(positions, head_dim)
        self.register_buffer("cos", cos, persistent=False)
        self.register_buffer("sin", sin, persistent=False)
        self.quarter = head_dim // 4

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        q = self.quarter
        y_u, y_v, x_u, x_v = (tokens[..., i * q : (i + 1) * q] for i in range(4))
        rotated = torch.cat([-y_v, y_u, -x_v, x_u], dim=-1)
        return tokens * self.cos + rotated * self.sin
