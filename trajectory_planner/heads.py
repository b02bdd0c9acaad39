"""Trajectory head (ego modes as offsets from their intent anchor, in the anchors' frame) and motion head
(agent futures)."""
from __future__ import annotations

import torch
from torch import nn

from cogad.perception.layers import mlp


def _mode_scorer(dim: int, num_modes: int) -> nn.Module | None:
    """Mode logits head; none with a single mode (the 'no trajectory uncertainty' ablation), where a
    softmax over one mode is constant and a score could learn nothing."""
    return mlp(dim, 1, out_bias=False) if num_modes > 1 else None


def _mode_logits(scorer: nn.Module | None, instances: torch.Tensor) -> torch.Tensor:
    return scorer(instances).squeeze(-1) if scorer is not None else instances.new_zeros(instances.shape[:-1])


class TrajectoryHead(nn.Module):
    """(B, I, M, D) instances + anchors (I, T, 2) -> trajectories (B, I, M, T, 2) [m], mode logits (B, I, M)."""

    def __init__(self, dim: int, steps: int, num_modes: int = 6):
        super().__init__()
        self.steps = steps
        self.offset = mlp(dim, steps * 2)
        self.score = _mode_scorer(dim, num_modes)

    def forward(self, instances: torch.Tensor, anchors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        offsets = self.offset(instances).unflatten(-1, (self.steps, 2))
        return anchors[None, :, None] + offsets, _mode_logits(self.score, instances)


class MotionHead(nn.Module):
    """(B, A, M, D) motion instances + detected centres (B, A, 2) -> futures (B, A, M, T, 2) [m] in the
    ego frame (predicted as per-step displacements from the agent's centre, summed), logits (B, A, M)."""

    def __init__(self, dim: int, steps: int, num_modes: int = 6):
        super().__init__()
        self.steps = steps
        self.delta = mlp(dim, steps * 2)
        self.score = _mode_scorer(dim, num_modes)

    def forward(self, instances: torch.Tensor, centres: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        steps = self.delta(instances).unflatten(-1, (self.steps, 2)).cumsum(-2)
        return centres[:, :, None, None] + steps, _mode_logits(self.score, instances)
