"""Intent-level planning: Q_ego = E_ego + E_cmd + E_intent, one ego query per anchor, the Ego
Transformer over the ego adapter's BEV, and the intent head that scores the anchors after the
hierarchical perception (after the cross-task instance interaction), as the paper places it."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cogad.intent_planner.anchors import OnlineKMeansAnchors
from cogad.perception.decoder import QueryBevDecoder
from cogad.perception.layers import mlp

NUM_COMMANDS = 3
# anchors span up to ~90 m; dividing by this gives the intent encoder O(1) inputs
ANCHOR_SCALE_M = 30.0


@dataclass(frozen=True)
class IntentOutput:
    """ego_instances: (B, I, D) I_ego, one per intent anchor; anchors: (I, T, 2) [m] ego frame
    (detached: the planner reads them, only L_k-means moves them)."""

    ego_instances: torch.Tensor
    anchors: torch.Tensor


class IntentPlanner(nn.Module):
    """The ego queries and the Ego Transformer.

    intent_uncertainty=False is the paper's ablation: a single anchor (the mean future), hence one
    ego query and no intent head, so that only the trajectory modes carry the multi-modality.
    bev_interaction=False is the other ablation: the ego queries skip the BEV and meet only the
    instances (in the cross-task interaction that follows)."""

    def __init__(self, dim: int, heads: int, layers: int, num_intents: int, steps: int,
                 intent_uncertainty: bool = True, bev_interaction: bool = True):
        super().__init__()
        self.intent_uncertainty = intent_uncertainty
        self.bev_interaction = bev_interaction
        self.anchors = OnlineKMeansAnchors(num_intents if intent_uncertainty else 1, steps)
        self.ego_embedding = nn.Parameter(torch.randn(1, 1, dim) * 0.02)  # E_ego
        self.command_embedding = nn.Embedding(NUM_COMMANDS, dim)  # E_cmd
        self.intent_encoder = nn.Sequential(nn.Linear(steps * 2, dim), nn.GELU(), nn.Linear(dim, dim))  # E_intent from anchor points
        self.decoder = QueryBevDecoder(dim, heads, layers) if bev_interaction else None

    def forward(self, ego_bev_tokens: torch.Tensor, command: torch.Tensor) -> IntentOutput:
        """ego_bev_tokens (B, N, D); command (B,) long."""
        anchors = self.anchors.anchors.detach()
        queries = (self.ego_embedding + self.command_embedding(command)[:, None]
                   + self.intent_encoder(anchors.flatten(1) / ANCHOR_SCALE_M)[None])  # (B, I, D)
        ego = self.decoder(queries, ego_bev_tokens) if self.decoder is not None else queries
        return IntentOutput(ego, anchors)


class IntentHead(nn.Module):
    """Intent logits (B, I) from the ego instances after the hierarchical perception (B, I, M, D).

    Each anchor's mode instances are max-pooled into one vector, and one shared head scores it. The
    paper pools the ego queries "along the anchor dimension" before its intent head; a shared score per
    anchor keeps which anchor each query stands for, where a pool over all anchors followed by a
    30-way classifier would have to relearn it. With intent_uncertainty=False there is one anchor and
    nothing to score (zeros)."""

    def __init__(self, dim: int, enabled: bool = True):
        super().__init__()
        self.score = mlp(dim, 1, out_bias=False) if enabled else None

    def forward(self, ego_instances: torch.Tensor) -> torch.Tensor:
        if self.score is None:
            return ego_instances.new_zeros(ego_instances.shape[:2])
        return self.score(ego_instances.max(dim=2).values).squeeze(-1)


def intent_grounding_loss(intent_logits: torch.Tensor, labels: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Cross-entropy of the intent head against the nearest-anchor label (B,)."""
    if valid is not None:
        if not valid.any():
            return intent_logits.sum() * 0.0
        intent_logits, labels = intent_logits[valid], labels[valid]
    return F.cross_entropy(intent_logits, labels)
