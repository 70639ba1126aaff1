"""The three exportable graphs as thin modules over `STA`, with the contract's I/O order."""

from __future__ import annotations

import torch
from torch import nn

from export.model import STA
from vista_edge.contract import DECODER, ENCODER, IMAGE_SIZE, NUM_HOOKED, NUM_TOKENS, POINT_HEAD


class EncoderGraph(nn.Module):
    def __init__(self, model: STA) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.model.encode(image)


class DecoderGraph(nn.Module):
    """Both streams in one run: (rot9, t, conf, hidden) for ij, then for ji."""

    def __init__(self, model: STA) -> None:
        super().__init__()
        self.model = model

    def forward(self, tokens_i: torch.Tensor, tokens_j: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.model.decode(tokens_i, tokens_j)
        return (out.rot9_ij, out.t_ij, out.conf_ij, out.hidden_ij, out.rot9_ji, out.t_ji, out.conf_ji, out.hidden_ji)


class PointHeadGraph(nn.Module):
    """Batch dimension dropped on output: pts3d (224, 224, 3), conf (224, 224)."""

    def __init__(self, model: STA) -> None:
        super().__init__()
        self.model = model

    def forward(self, tokens: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        pts3d, conf = self.model.points(tokens, hidden)
        return pts3d[0], conf[0]


def graph_module(role: str, model: STA) -> nn.Module:
    return {ENCODER: EncoderGraph, DECODER: DecoderGraph, POINT_HEAD: PointHeadGraph}[role](model).eval()


def example_inputs(role: str, model: STA) -> tuple[torch.Tensor, ...]:
    """Zero tensors of the graph's fixed input shapes (tracing only needs the shapes)."""
    enc, dec = model.config.enc_embed_dim, model.config.dec_embed_dim
    tokens = torch.zeros(1, NUM_TOKENS, enc)
    if role == ENCODER:
        return (torch.zeros(1, 3, IMAGE_SIZE, IMAGE_SIZE),)
    if role == DECODER:
        return (tokens, tokens.clone())
    return (tokens, torch.zeros(1, NUM_HOOKED, NUM_TOKENS, dec))
