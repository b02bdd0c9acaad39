"""Intent-level planning: Q_ego = E_ego + E_cmd + E_intent, one ego query per anchor, the Ego
Transformer over the ego adapter's BEV, pooling over the anchor dimension, the intent head."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cogad.intent_planner.anchors import OnlineKMeansAnchors
from cogad.perception.decoder import QueryBevDecoder
from cogad.perception.layers import mlp

NUM_COMMANDS = 3


@dataclass(frozen=True)
class IntentOutput:
    """ego_instances: (B, I, D) I_ego, one per intent anchor; intent_logits: (B, I);
    anchors: (I, T, 2) [m] ego frame (detached: the planner reads them, only L_k-means moves them)."""

    ego_instances: torch.Tensor
    intent_logits: torch.Tensor
    anchors: torch.Tensor


class IntentPlanner(nn.Module):
    """intent_uncertainty=False is the paper's ablation: a single anchor (the mean future), hence one
    ego query and no intent head, so that only the trajectory modes carry the multi-modality.
    bev_interaction=False is the other ablation: the ego queries skip the BEV and meet only instances.
    ego_speed_input=True adds an embedding of the ego speed to E_ego: not the paper's setting (it
    uses no ego state), an option so that the difference can be measured."""

    def __init__(self, dim: int, heads: int, layers: int, num_intents: int, steps: int,
                 intent_uncertainty: bool = True, bev_interaction: bool = True, ego_speed_input: bool = False):
        super().__init__()
        self.speed_encoder = nn.Sequential(nn.Linear(1, dim), nn.GELU(), nn.Linear(dim, dim)) if ego_speed_input else None
        self.intent_uncertainty = intent_uncertainty
        self.bev_interaction = bev_interaction
        self.anchors = OnlineKMeansAnchors(num_intents if intent_uncertainty else 1, steps)
        self.ego_embedding = nn.Parameter(torch.randn(1, 1, dim) * 0.02)  # E_ego
        self.command_embedding = nn.Embedding(NUM_COMMANDS, dim)  # E_cmd
        self.intent_encoder = nn.Sequential(nn.Linear(steps * 2, dim), nn.GELU(), nn.Linear(dim, dim))  # E_intent from anchor points
        self.decoder = QueryBevDecoder(dim, heads, layers) if bev_interaction else None
        self.intent_head = mlp(dim, num_intents) if intent_uncertainty else None

    def forward(self, ego_bev_tokens: torch.Tensor, command: torch.Tensor,
                ego_speed: torch.Tensor | None = None) -> IntentOutput:
        """ego_bev_tokens (B, N, D); command (B,) long; ego_speed (B,) [m/s], required only with
        ego_speed_input."""
        b = ego_bev_tokens.shape[0]
        anchors = self.anchors.anchors.detach()
        # anchors span tens of metres; dividing by 10 gives the encoder O(1) inputs
        queries = (self.ego_embedding + self.command_embedding(command)[:, None]
                   + self.intent_encoder(anchors.flatten(1) / 10.0)[None])  # (B, I, D)
        if self.speed_encoder is not None:
            if ego_speed is None:
                raise ValueError("IntentPlanner was built with ego_speed_input=True: pass ego_speed (B,) [m/s]")
            queries = queries + self.speed_encoder(ego_speed.to(queries.dtype)[:, None] / 10.0)[:, None]
        ego = self.decoder(queries, ego_bev_tokens) if self.decoder is not None else queries
        if self.intent_head is None:
            return IntentOutput(ego, ego.new_zeros(b, 1), anchors)
        pooled = ego.max(dim=1).values  # pool over the anchor dimension
        return IntentOutput(ego, self.intent_head(pooled), anchors)


def intent_grounding_loss(intent_logits: torch.Tensor, labels: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Cross-entropy of the intent head against the nearest-anchor label (B,)."""
    if valid is not None:
        if not valid.any():
            return intent_logits.sum() * 0.0
        intent_logits, labels = intent_logits[valid], labels[valid]
    return F.cross_entropy(intent_logits, labels)
