"""Transformer blocks of the STA network, parameter names as in the official state dict."""

from __future__ import annotations

import torch
from torch import nn

from export.config import HEAD_DIM, LAYER_NORM_EPS, MLP_RATIO
from export.rope import RoPE2D


def layer_norm(dim: int) -> nn.LayerNorm:
    return nn.LayerNorm(dim, eps=LAYER_NORM_EPS)


def _split_heads(x: torch.Tensor, num_heads: int) -> torch.Tensor:
    batch, tokens, _ = x.shape
    return x.reshape(batch, tokens, num_heads, HEAD_DIM).transpose(1, 2)


def _attend(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Plain softmax attention; heads concatenated back in head order."""
    scores = (q @ k.transpose(-2, -1)) * (HEAD_DIM**-0.5)
    out = scores.softmax(dim=-1) @ v
    batch, heads, tokens, _ = out.shape
    return out.transpose(1, 2).reshape(batch, tokens, heads * HEAD_DIM)


class Mlp(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, MLP_RATIO * dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(MLP_RATIO * dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class SelfAttention(nn.Module):
    """Fused qkv projection: output channel s*D + h*Dh + e for s in (q, k, v)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.num_heads = dim // HEAD_DIM
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, rope: RoPE2D) -> torch.Tensor:
        batch, tokens, _ = x.shape
        qkv = self.qkv(x).reshape(batch, tokens, 3, self.num_heads, HEAD_DIM).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        return self.proj(_attend(rope(q), rope(k), v))


class CrossAttention(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.num_heads = dim // HEAD_DIM
        self.projq = nn.Linear(dim, dim)
        self.projk = nn.Linear(dim, dim)
        self.projv = nn.Linear(dim, dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, query: torch.Tensor, memory: torch.Tensor, rope: RoPE2D) -> torch.Tensor:
        q = rope(_split_heads(self.projq(query), self.num_heads))
        k = rope(_split_heads(self.projk(memory), self.num_heads))
        v = _split_heads(self.projv(memory), self.num_heads)
        return self.proj(_attend(q, k, v))


class EncoderBlock(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = SelfAttention(dim)
        self.norm2 = layer_norm(dim)
        self.mlp = Mlp(dim)

    def forward(self, x: torch.Tensor, rope: RoPE2D) -> torch.Tensor:
        x = x + self.attn(self.norm1(x), rope)
        return x + self.mlp(self.norm2(x))


class DecoderBlock(nn.Module):
    """x attends to itself, then to the other view's tokens y (normalised by `norm_y`)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = SelfAttention(dim)
        self.cross_attn = CrossAttention(dim)
        self.norm2 = layer_norm(dim)
        self.norm3 = layer_norm(dim)
        self.mlp = Mlp(dim)
        self.norm_y = layer_norm(dim)

    def forward(self, x: torch.Tensor, y: torch.Tensor, rope: RoPE2D) -> torch.Tensor:
        x = x + self.attn(self.norm1(x), rope)
        x = x + self.cross_attn(self.norm2(x), self.norm_y(y), rope)
        return x + self.mlp(self.norm3(x))
