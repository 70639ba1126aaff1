"""DPT point head: four hooked token maps fused into a 224x224 pointmap with confidence.

Widths (feature_dim, layer_dims, last_dim) come from the config so the tiny bundled model
can be small; the official checkpoint gives 256 / [96, 192, 384, 768] / 128. Module names
follow the official state dict, including the `layer_rn` alias list and the unused
`refinenet4.resConfUnit1`, so checkpoints load strictly.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional

from export.config import GRID, STAConfig


def _upsample2(x: torch.Tensor) -> torch.Tensor:
    return functional.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)


class ResidualConvUnit(nn.Module):
    """x + conv2(relu(conv1(relu(x)))): the skip adds the un-activated input."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, 3, padding=1)
        self.conv2 = nn.Conv2d(dim, dim, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(functional.relu(self.conv1(functional.relu(x))))


class FusionBlock(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.out_conv = nn.Conv2d(dim, dim, 1)
        self.resConfUnit1 = ResidualConvUnit(dim)
        self.resConfUnit2 = ResidualConvUnit(dim)

    def forward(self, coarse: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        out = coarse if skip is None else coarse + self.resConfUnit1(skip)
        return self.out_conv(_upsample2(self.resConfUnit2(out)))


class Scratch(nn.Module):
    def __init__(self, layer_dims: tuple[int, ...], feature_dim: int) -> None:
        super().__init__()
        self.layer1_rn, self.layer2_rn, self.layer3_rn, self.layer4_rn = (
            nn.Conv2d(d, feature_dim, 3, padding=1, bias=False) for d in layer_dims
        )
        # The official model registers the same four convs a second time under this name.
        self.layer_rn = nn.ModuleList([self.layer1_rn, self.layer2_rn, self.layer3_rn, self.layer4_rn])
        self.refinenet1, self.refinenet2, self.refinenet3, self.refinenet4 = (
            FusionBlock(feature_dim) for _ in range(4)
        )


class DPT(nn.Module):
    def __init__(self, config: STAConfig) -> None:
        super().__init__()
        dims = config.layer_dims
        feature_dim, last_dim = config.feature_dim, config.last_dim
        hook_dims = (config.enc_embed_dim, config.dec_embed_dim, config.dec_embed_dim, config.dec_embed_dim)
        self.scratch = Scratch(dims, feature_dim)
        self.head = nn.Sequential(
            nn.Conv2d(feature_dim, feature_dim // 2, 3, padding=1),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
            nn.Conv2d(feature_dim // 2, last_dim, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(last_dim, 4, 1),
        )
        self.act_postprocess = nn.ModuleList(
            [
                nn.Sequential(nn.Conv2d(hook_dims[0], dims[0], 1), nn.ConvTranspose2d(dims[0], dims[0], 4, stride=4)),
                nn.Sequential(nn.Conv2d(hook_dims[1], dims[1], 1), nn.ConvTranspose2d(dims[1], dims[1], 2, stride=2)),
                nn.Sequential(nn.Conv2d(hook_dims[2], dims[2], 1)),
                nn.Sequential(nn.Conv2d(hook_dims[3], dims[3], 1), nn.Conv2d(dims[3], dims[3], 3, stride=2, padding=1)),
            ]
        )

    def forward(self, hooked: list[torch.Tensor]) -> torch.Tensor:
        """Four (B, 196, C) token maps -> raw (B, 4, 224, 224) x, y, z, conf-logit."""
        maps = []
        for index, tokens in enumerate(hooked):
            grid = tokens.transpose(1, 2).reshape(tokens.shape[0], tokens.shape[2], GRID, GRID)
            maps.append(self.scratch.layer_rn[index](self.act_postprocess[index](grid)))
        scratch = self.scratch
        path = scratch.refinenet4(maps[3])
        path = scratch.refinenet3(path, maps[2])
        path = scratch.refinenet2(path, maps[1])
        path = scratch.refinenet1(path, maps[0])
        return self.head(path)


class PointHead(nn.Module):
    """Matches the official `downstream_head_pts` prefix (`.dpt.*`)."""

    def __init__(self, config: STAConfig) -> None:
        super().__init__()
        self.dpt = DPT(config)

    def forward(self, hooked: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """-> pts3d (B, 224, 224, 3) and conf (B, 224, 224) by the official exp post-processing.

        expm1 is written exp - 1: the ONNX exporter has no expm1 (OFFICIAL_FACTS §12).
        """
        raw = self.dpt(hooked).permute(0, 2, 3, 1)
        xyz = raw[..., 0:3]
        dist = xyz.norm(dim=-1, keepdim=True)
        pts3d = xyz / dist.clamp(min=1e-8) * (torch.exp(dist) - 1.0)
        conf = 1.0 + torch.exp(raw[..., 3])
        return pts3d, conf
