"""BEV encoder: the raster history (C, H, W) -> BEV features F_bev (D, H', W').

The paper uses BEVFormer on cameras; our input is already a top-down raster, so a small residual CNN
plays its role. Its receptive field spans the history channels, so motion (the dash shift between
frames) is visible to it. A learned positional embedding tells each BEV cell where it lies.
"""
from __future__ import annotations

import torch
from torch import nn


class _ResBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.GroupNorm(8, channels), nn.GELU(),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.GroupNorm(8, channels),
        )
        self.act = nn.GELU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


class RasterBevEncoder(nn.Module):
    """in_channels raster channels -> dim features on a (bev_h, bev_w) grid.

    Stride-2 convolutions halve the raster while it is at least twice the BEV grid (the first one
    reads the raster at full resolution, so the few-pixel shift of the dashes between history frames
    is seen before any pooling), an adaptive pooling lands exactly on the grid, and `stages`
    residual blocks refine it.
    """

    def __init__(self, in_channels: int, dim: int, bev_h: int, bev_w: int, stages: int = 2,
                 raster_hw: tuple[int, int] = (100, 100), stem_channels: int = 32):
        super().__init__()
        if dim % 8 or stem_channels % 8:
            raise ValueError(f"RasterBevEncoder: dim and stem_channels must be multiples of 8 (GroupNorm), got {dim}, {stem_channels}")
        self.bev_h, self.bev_w = bev_h, bev_w
        layers: list[nn.Module] = []
        h, w, ch, out = raster_hw[0], raster_hw[1], in_channels, stem_channels
        while h >= 2 * bev_h and w >= 2 * bev_w:
            layers += [nn.Conv2d(ch, out, 3, stride=2, padding=1, bias=False), nn.GroupNorm(8, out), nn.GELU()]
            h, w, ch, out = (h + 1) // 2, (w + 1) // 2, out, dim
        if ch != dim:
            layers += [nn.Conv2d(ch, dim, 3, padding=1, bias=False), nn.GroupNorm(8, dim), nn.GELU()]
        self.stem = nn.Sequential(*layers)
        self.blocks = nn.Sequential(*[_ResBlock(dim) for _ in range(stages)])
        self.pos = nn.Parameter(torch.zeros(1, dim, bev_h, bev_w))
        nn.init.trunc_normal_(self.pos, std=0.02)

    def forward(self, raster: torch.Tensor) -> torch.Tensor:
        """raster (B, C, H, W) float -> F_bev (B, dim, bev_h, bev_w)."""
        if raster.ndim != 4:
            raise ValueError(f"RasterBevEncoder expects (B, C, H, W), got {tuple(raster.shape)}")
        x = self.stem(raster)
        if x.shape[-2:] != (self.bev_h, self.bev_w):
            x = nn.functional.adaptive_avg_pool2d(x, (self.bev_h, self.bev_w))
        return self.blocks(x) + self.pos


class BevAdapter(nn.Module):
    """One per task (ego, map, agent): a residual 1x1-3x3 bottleneck that specialises F_bev.

    With enabled=False it is the identity (the paper's "no BEV adapter" ablation).
    """

    def __init__(self, dim: int, enabled: bool = True):
        super().__init__()
        self.enabled = enabled
        self.body = nn.Sequential(
            nn.Conv2d(dim, dim // 2, 1), nn.GELU(), nn.Conv2d(dim // 2, dim // 2, 3, padding=1, groups=dim // 8),
            nn.GELU(), nn.Conv2d(dim // 2, dim, 1),
        ) if enabled else nn.Identity()

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        return bev + self.body(bev) if self.enabled else bev


def flatten_bev(bev: torch.Tensor) -> torch.Tensor:
    """(B, D, H, W) -> (B, H*W, D) tokens for attention."""
    return bev.flatten(2).transpose(1, 2)
