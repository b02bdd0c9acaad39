"""MapTransformer: hierarchical point queries (element + point embeddings, MapTR practice) read the
map adapter's BEV; heads give each element's class and its polyline."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from cogad.perception.decoder import QueryBevDecoder
from cogad.perception.layers import BevExtent, mlp
from cogad.perception.matching import class_cost, clamp_classes, hungarian_match, object_probability, set_classification_loss


@dataclass(frozen=True)
class MapElements:
    """logits: (B, M, num_classes + 1) [last = no element]; points: (B, M, P, 2) [m] ego frame;
    features: (B, M, D) map instances I_map (point features pooled per element)."""

    logits: torch.Tensor
    points: torch.Tensor
    features: torch.Tensor

    @property
    def scores(self) -> torch.Tensor:
        return object_probability(self.logits)


class MapTransformer(nn.Module):
    def __init__(self, dim: int, heads: int, layers: int, num_elements: int, points_per_element: int,
                 num_classes: int, x_range: tuple[float, float], y_range: tuple[float, float]):
        super().__init__()
        self.num_elements, self.points = num_elements, points_per_element
        self.element_queries = nn.Parameter(torch.randn(num_elements, 1, dim) * 0.02)
        self.point_queries = nn.Parameter(torch.randn(1, points_per_element, dim) * 0.02)
        self.decoder = QueryBevDecoder(dim, heads, layers)
        self.point_head = mlp(dim, 2)
        self.cls_head = nn.Linear(dim, num_classes + 1)
        self.extent = BevExtent(x_range, y_range)

    def forward(self, bev_tokens: torch.Tensor) -> MapElements:
        b = bev_tokens.shape[0]
        q = (self.element_queries + self.point_queries).flatten(0, 1)  # (M*P, D)
        out = self.decoder(q.expand(b, -1, -1), bev_tokens).view(b, self.num_elements, self.points, -1)
        pts = self.extent(self.point_head(out))
        features = out.mean(2)
        return MapElements(self.cls_head(features), pts, features)


def polyline_distance(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean point L1 (B, M, T) between predicted (B, M, P, 2) and target (B, T, P, 2) polylines, the
    smaller of both point orders, since a painted line has no direction (MapTR's permutation trick)."""
    fwd = (pred[:, :, None] - target[:, None]).abs().sum(-1).mean(-1)
    rev = (pred[:, :, None] - target.flip(2)[:, None]).abs().sum(-1).mean(-1)
    return torch.minimum(fwd, rev)


def map_loss(pred: MapElements, points: torch.Tensor, classes: torch.Tensor, mask: torch.Tensor,
             no_object_weight: float = 0.1) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
    """Matched loss: cross-entropy on classes + order-free polyline L1. points (B, T, P, 2), classes (B, T)."""
    cls_t = clamp_classes(classes, pred.logits)
    dist = polyline_distance(pred.points, points)
    matches = hungarian_match(class_cost(pred.logits, cls_t) + 0.2 * dist, mask)
    reg, n = pred.points.sum() * 0.0, 0
    for b, (qi, ti) in enumerate(matches):
        if len(qi):
            reg = reg + dist[b, qi, ti].sum()
            n += len(qi)
    cls_l = set_classification_loss(pred.logits, matches, cls_t, no_object_weight)
    return cls_l + 0.5 * reg / max(n, 1), matches
