"""DetTransformer: agent queries read the agent adapter's BEV; heads give class, box, heading, speed."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cogad.perception.columns import AgentColumn
from cogad.perception.decoder import QueryBevDecoder
from cogad.perception.layers import BevExtent, mlp
from cogad.perception.matching import class_cost, clamp_classes, hungarian_match, object_probability, set_classification_loss


@dataclass(frozen=True)
class Detections:
    """Agent set predictions, ego frame.

    logits: (B, Q, num_classes + 1) [last = no object]; boxes: (B, Q, 4) [x m, y m, length m, width m];
    heading: (B, Q, 2) [cos, sin]; speed: (B, Q) [m/s]; features: (B, Q, D) agent instances I_agent.
    """

    logits: torch.Tensor
    boxes: torch.Tensor
    heading: torch.Tensor
    speed: torch.Tensor
    features: torch.Tensor

    @property
    def scores(self) -> torch.Tensor:
        """(B, Q) probability that each query is an object of any class."""
        return object_probability(self.logits)

    @property
    def yaw(self) -> torch.Tensor:
        return torch.atan2(self.heading[..., 1], self.heading[..., 0])


class DetTransformer(nn.Module):
    def __init__(self, dim: int, heads: int, layers: int, num_queries: int, num_classes: int,
                 x_range: tuple[float, float], y_range: tuple[float, float]):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(num_queries, dim) * 0.02)
        self.decoder = QueryBevDecoder(dim, heads, layers)
        self.cls_head = nn.Linear(dim, num_classes + 1)
        self.box_head = mlp(dim, 4)
        self.heading_head = mlp(dim, 2)
        self.speed_head = mlp(dim, 1)
        self.extent = BevExtent(x_range, y_range)

    def forward(self, bev_tokens: torch.Tensor) -> Detections:
        q = self.decoder(self.queries.expand(bev_tokens.shape[0], -1, -1), bev_tokens)
        raw = self.box_head(q)
        xy = self.extent(raw[..., :2])  # inside the BEV range
        size = F.softplus(raw[..., 2:]) + 0.5
        return Detections(self.cls_head(q), torch.cat([xy, size], -1), F.normalize(self.heading_head(q), dim=-1),
                          self.speed_head(q).squeeze(-1), q)


def detection_loss(det: Detections, agents: torch.Tensor, mask: torch.Tensor, no_object_weight: float = 0.1
                   ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
    """Matched set loss and the matching.

    agents: (B, A, 7) AgentColumn [x, y, yaw, length, width, speed, class]; mask: (B, A). Cost = class probability
    + L1 on centre, as DETR; loss = cross-entropy (no-object down-weighted) + L1 box + heading + speed.
    """
    cls_t = clamp_classes(agents[..., AgentColumn.CLASS], det.logits)
    cost = class_cost(det.logits, cls_t) + 0.2 * torch.cdist(det.boxes[..., :2], agents[..., :2], p=1)
    matches = hungarian_match(cost, mask)
    box_l, head_l, speed_l, n = det.boxes.sum() * 0.0, det.heading.sum() * 0.0, det.speed.sum() * 0.0, 0
    for b, (qi, ti) in enumerate(matches):
        if len(qi) == 0:
            continue
        tgt = agents[b, ti]
        box_l = box_l + (det.boxes[b, qi] - tgt[:, [AgentColumn.X, AgentColumn.Y, AgentColumn.LENGTH, AgentColumn.WIDTH]]).abs().sum()
        head_t = torch.stack([torch.cos(tgt[:, AgentColumn.YAW]), torch.sin(tgt[:, AgentColumn.YAW])], -1)
        head_l = head_l + (det.heading[b, qi] - head_t).abs().sum()
        speed_l = speed_l + (det.speed[b, qi] - tgt[:, AgentColumn.SPEED]).abs().sum()
        n += len(qi)
    cls_l = set_classification_loss(det.logits, matches, cls_t, no_object_weight)
    n = max(n, 1)
    return cls_l + (0.25 * box_l + head_l + 0.2 * speed_l) / n, matches
