"""Small layers shared by every head of the network."""
from __future__ import annotations

from torch import nn


def mlp(dim: int, out: int, out_bias: bool = True) -> nn.Sequential:
    """Two-layer perceptron dim -> dim -> out with GELU: the head shape used throughout the model.

    out_bias=False for scores normalised by a softmax over modes, where a shared bias cancels out
    and would never receive a gradient."""
    return nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, out, bias=out_bias))
