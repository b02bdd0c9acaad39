"""Cross-task instance interaction with shared mode embeddings (the paper's trajectory uncertainty).

I_ego = I_ego + E_mode and I_mot = I_agent + E_mode, with one E_mode table shared by planning and
motion prediction (mode_sharing=False gives each task its own table, the ablation). With a single
ego mode (the 'no trajectory uncertainty' ablation) the ego takes the table's first row and the
motion forecasts keep all their modes. Ego and motion
instances are concatenated and pass self-attention (SA), then cross-attention to the map instances
(CA), then self-attention again. The outputs of the BEV stage, the first SA and the final stage all
reach the heads through skip connections (summed after a per-stage projection).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class InteractionOutput:
    """ego: (B, I, M, D) planning instances per intent and mode; motion: (B, A, M, D) per agent and mode."""

    ego: torch.Tensor
    motion: torch.Tensor


class _Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.norm_q = nn.LayerNorm(dim)
        self.norm_kv = nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.ffn = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, 2 * dim), nn.GELU(), nn.Linear(2 * dim, dim))

    def forward(self, q: torch.Tensor, kv: torch.Tensor, attn_mask: torch.Tensor | None = None) -> torch.Tensor:
        k = self.norm_kv(kv)
        x = q + self.attn(self.norm_q(q), k, k, attn_mask=attn_mask, need_weights=False)[0]
        return x + self.ffn(x)


class CrossTaskInteraction(nn.Module):
    """instance_interaction=False skips SA/CA/SA (the paper's "no instance interaction" ablation);
    bidirectional=False lets the ego read the agents but not the agents the ego (one-way ablation)."""

    def __init__(self, dim: int, heads: int, ego_modes: int, motion_modes: int, mode_sharing: bool = True,
                 instance_interaction: bool = True, bidirectional: bool = True):
        super().__init__()
        if ego_modes > motion_modes and mode_sharing:
            raise ValueError(f"shared mode embeddings need ego_modes <= motion_modes, got {ego_modes} > {motion_modes}")
        self.num_ego_modes, self.num_motion_modes = ego_modes, motion_modes
        self.instance_interaction = instance_interaction
        self.bidirectional = bidirectional
        self.mode_embeddings = nn.Parameter(torch.randn(motion_modes if mode_sharing else ego_modes, dim) * 0.02)
        self.motion_mode_embeddings = None if mode_sharing else nn.Parameter(torch.randn(motion_modes, dim) * 0.02)
        if instance_interaction:
            self.self_attn_1 = _Attention(dim, heads)
            self.map_cross_attn = _Attention(dim, heads)
            self.self_attn_2 = _Attention(dim, heads)
            self.skips = nn.ModuleList([nn.Linear(dim, dim) for _ in range(3)])

    def _mask(self, num_ego: int, num_motion: int, device) -> torch.Tensor | None:
        if self.bidirectional:
            return None
        mask = torch.zeros(num_ego + num_motion, num_ego + num_motion, dtype=torch.bool, device=device)
        mask[num_ego:, :num_ego] = True  # motion tokens may not attend to ego tokens
        return mask

    def forward(self, ego: torch.Tensor, agents: torch.Tensor, map_instances: torch.Tensor) -> InteractionOutput:
        """ego (B, I, D), agents (B, A, D), map_instances (B, E, D)."""
        b, i, d = ego.shape
        a = agents.shape[1]
        m, n = self.num_ego_modes, self.num_motion_modes
        ego_table = self.mode_embeddings[:m]
        motion_table = self.mode_embeddings if self.motion_mode_embeddings is None else self.motion_mode_embeddings
        ego_m = (ego[:, :, None] + ego_table).reshape(b, i * m, d)
        mot_m = (agents[:, :, None] + motion_table).reshape(b, a * n, d)
        if not self.instance_interaction:
            return InteractionOutput(ego_m.view(b, i, m, d), mot_m.view(b, a, n, d))
        stage0 = torch.cat([ego_m, mot_m], 1)
        mask = self._mask(i * m, a * n, ego.device)
        stage1 = self.self_attn_1(stage0, stage0, mask)
        stage2 = self.map_cross_attn(stage1, map_instances)
        stage3 = self.self_attn_2(stage2, stage2, mask)
        fused = self.skips[0](stage0) + self.skips[1](stage1) + self.skips[2](stage3)
        return InteractionOutput(fused[:, : i * m].view(b, i, m, d), fused[:, i * m:].view(b, a, n, d))
