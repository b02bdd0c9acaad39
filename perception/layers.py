"""Small layers shared by every head of the network."""
from __future__ import annotations

from torch import nn


def mlp(dim: int, out: int) -> nn.Sequential:
    """Two-layer perceptron dim -> dim -> out with GELU: the head shape used throughout the model."""
    return nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, out))
