"""Query decoder shared by the Det, Map and Ego transformers: queries attend to BEV tokens."""
from __future__ import annotations

import torch
from torch import nn


class QueryBevDecoder(nn.Module):
    """`layers` pre-norm transformer decoder layers: self-attention among queries, cross-attention to
    the BEV tokens, feed-forward. This is the paper's Transformer(Q, K, V=Adapter(F_bev))."""

    def __init__(self, dim: int, heads: int, layers: int, ffn_mult: int = 2, dropout: float = 0.0):
        super().__init__()
        layer = nn.TransformerDecoderLayer(dim, heads, dim_feedforward=ffn_mult * dim, dropout=dropout,
                                           batch_first=True, norm_first=True, activation="gelu")
        self.decoder = nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(dim))

    def forward(self, queries: torch.Tensor, bev_tokens: torch.Tensor) -> torch.Tensor:
        """queries (B, Q, D), bev_tokens (B, N, D) -> (B, Q, D)."""
        return self.decoder(queries, bev_tokens)
