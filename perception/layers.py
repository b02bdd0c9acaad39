"""Small layers shared by every head of the network."""
from __future__ import annotations

import torch
from torch import nn


def mlp(dim: int, out: int, out_bias: bool = True) -> nn.Sequential:
    """Two-layer perceptron dim -> dim -> out with GELU: the head shape used throughout the model.

    out_bias=False for scores normalised by a softmax over modes, where a shared bias cancels out
    and would never receive a gradient."""
    return nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, out, bias=out_bias))


class BevExtent(nn.Module):
    """Maps unbounded outputs (..., 2) onto points inside the BEV, x in x_range and y in y_range [m]
    (ego frame; the ranges need not be centred on the ego), through a tanh about the BEV's centre."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float]):
        super().__init__()
        lo = torch.tensor([x_range[0], y_range[0]], dtype=torch.float32)
        hi = torch.tensor([x_range[1], y_range[1]], dtype=torch.float32)
        self.register_buffer("centre", (lo + hi) / 2)
        self.register_buffer("half_extent", (hi - lo) / 2)

    def forward(self, raw: torch.Tensor) -> torch.Tensor:
        return self.centre + torch.tanh(raw) * self.half_extent
