"""Trajectory head (ego modes as offsets from their intent anchor) and motion head (agent futures)."""
from __future__ import annotations

import torch
from torch import nn

from perception.layers import mlp


class TrajectoryHead(nn.Module):
    """(B, I, M, D) instances + anchors (I, T, 2) -> trajectories (B, I, M, T, 2) [m], mode logits (B, I, M)."""

    def __init__(self, dim: int, steps: int):
        super().__init__()
        self.steps = steps
        self.offset = mlp(dim, steps * 2)
        self.score = mlp(dim, 1)

    def forward(self, instances: torch.Tensor, anchors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        offsets = self.offset(instances).unflatten(-1, (self.steps, 2))
        return anchors[None, :, None] + offsets, self.score(instances).squeeze(-1)


class MotionHead(nn.Module):
    """(B, A, M, D) motion instances + detected centres (B, A, 2) -> futures (B, A, M, T, 2) [m] in the
    ego frame (predicted as per-step displacements from the agent's centre, summed), logits (B, A, M)."""

    def __init__(self, dim: int, steps: int):
        super().__init__()
        self.steps = steps
        self.delta = mlp(dim, steps * 2)
        self.score = mlp(dim, 1)

    def forward(self, instances: torch.Tensor, centres: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        steps = self.delta(instances).unflatten(-1, (self.steps, 2)).cumsum(-2)
        return centres[:, :, None, None] + steps, self.score(instances).squeeze(-1)
