"""MapTransformer: hierarchical point queries (element + point embeddings, MapTR practice) read the
map adapter's BEV; heads give each element's class and its polyline."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from perception.decoder import QueryBevDecoder
from perception.layers import mlp
from perception.matching import hungarian_match


@dataclass(frozen=True)
class MapElements:
    """logits: (B, M, num_classes + 1) [last = no element]; points: (B, M, P, 2) [m] ego frame;
    features: (B, M, D) map instances I_map (point features pooled per element)."""

    logits: torch.Tensor
    points: torch.Tensor
    features: torch.Tensor

    @property
    def scores(self) -> torch.Tensor:
        return 1.0 - self.logits.softmax(-1)[..., -1]


class MapTransformer(nn.Module):
    def __init__(self, dim: int, heads: int, layers: int, num_elements: int, points_per_element: int,
                 num_classes: int, xy_scale: tuple[float, float]):
        super().__init__()
        self.num_elements, self.points = num_elements, points_per_element
        self.element_queries = nn.Parameter(torch.randn(num_elements, 1, dim) * 0.02)
        self.point_queries = nn.Parameter(torch.randn(1, points_per_element, dim) * 0.02)
        self.decoder = QueryBevDecoder(dim, heads, layers)
        self.point_head = mlp(dim, 2)
        self.cls_head = nn.Linear(dim, num_classes + 1)
        self.register_buffer("xy_scale", torch.tensor(xy_scale, dtype=torch.float32))

    def forward(self, bev_tokens: torch.Tensor) -> MapElements:
        b = bev_tokens.shape[0]
        q = (self.element_queries + self.point_queries).flatten(0, 1)  # (M*P, D)
        out = self.decoder(q.expand(b, -1, -1), bev_tokens).view(b, self.num_elements, self.points, -1)
        pts = torch.tanh(self.point_head(out)) * self.xy_scale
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
    num_classes = pred.logits.shape[-1] - 1
    prob = pred.logits.softmax(-1)
    cls_t = classes.long().clamp(0, num_classes - 1)
    dist = polyline_distance(pred.points, points)
    cost = -prob.gather(-1, cls_t[:, None, :].expand(-1, prob.shape[1], -1)) + 0.2 * dist
    matches = hungarian_match(cost, mask)
    target_cls = torch.full(pred.logits.shape[:2], num_classes, dtype=torch.long, device=pred.logits.device)
    reg, n = pred.points.sum() * 0.0, 0
    for b, (qi, ti) in enumerate(matches):
        if len(qi):
            target_cls[b, qi] = cls_t[b, ti]
            reg = reg + dist[b, qi, ti].sum()
            n += len(qi)
    weight = torch.ones(num_classes + 1, device=pred.logits.device)
    weight[-1] = no_object_weight
    cls_l = F.cross_entropy(pred.logits.flatten(0, 1), target_cls.flatten(), weight=weight)
    return cls_l + 0.5 * reg / max(n, 1), matches
