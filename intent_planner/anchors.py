"""Intent anchors learned by online K-means over ground-truth ego futures.

Training starts them from K-means over the training split's futures (k-means++ seeding, then Lloyd
iterations; `initialise_from`), as DiffusionDrive and VADv2 build their anchors offline, so that
every anchor starts where futures are, including the 60-90 m futures of highway speeds; the online
K-means then refines them as the paper does.

The anchors are parameters; L_k-means = mean squared distance of each ground-truth future to its
nearest anchor. Gradient steps on it move every anchor toward the mean of the futures assigned to it,
which is online (mini-batch) K-means. The paper does not say how empty clusters are handled; we
re-seed an anchor that has won no sample for a while with the batch future farthest from every
anchor (the usual k-means++ style repair), through an explicit call, so that no anchor stays dead.
"""
from __future__ import annotations

import torch
from torch import nn


def anchor_distances(anchors: torch.Tensor, futures: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared distance (B, K) [m^2] of futures (B, T, 2) to every anchor of anchors (K, T, 2),
    over the valid steps of mask (B, T)."""
    sq = (futures[:, None] - anchors[None]).pow(2).sum(-1)  # (B, K, T)
    if mask is None:
        return sq.mean(-1)
    m = mask[:, None].to(sq.dtype)
    return (sq * m).sum(-1) / m.sum(-1).clamp(min=1.0)


def nearest_anchor(anchors: torch.Tensor, futures: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Index (B,) of the anchor nearest each future: the intent label. Takes the anchors as a tensor,
    so that it serves an exported network's output (PlanOutput.anchors) as well as the module."""
    with torch.no_grad():
        return anchor_distances(anchors, futures, mask).argmin(dim=1)


class OnlineKMeansAnchors(nn.Module):
    """num_anchors anchors of shape (steps, 2) [m], ego frame.

    init_scale: spread [m] of the initial anchors, fanned out forward so that they start near plausible
    futures. usage_decay: EMA decay of each anchor's share of assignments, used to find dead anchors.
    """

    def __init__(self, num_anchors: int = 30, steps: int = 6, init_scale: float = 20.0, usage_decay: float = 0.99,
                 seed: int = 0):
        super().__init__()
        if num_anchors < 1 or steps < 1:
            raise ValueError(f"OnlineKMeansAnchors needs num_anchors >= 1 and steps >= 1, got {num_anchors}, {steps}")
        gen = torch.Generator().manual_seed(seed)
        end = torch.stack([torch.rand(num_anchors, generator=gen) * init_scale * 2,
                           (torch.rand(num_anchors, generator=gen) - 0.5) * init_scale * 0.5], dim=-1)
        fraction = torch.arange(1, steps + 1, dtype=torch.float32) / steps
        self.anchors = nn.Parameter(end[:, None, :] * fraction[None, :, None])  # straight lines to random ends
        self.usage_decay = usage_decay
        self.register_buffer("usage", torch.full((num_anchors,), 1.0 / num_anchors))

    @property
    def num_anchors(self) -> int:
        return self.anchors.shape[0]

    def distances(self, futures: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Mean squared distance (B, K) [m^2] of futures (B, T, 2) to every anchor, over valid steps."""
        return anchor_distances(self.anchors, futures, mask)

    def assign(self, futures: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Index (B,) of the nearest anchor: the intent label."""
        return nearest_anchor(self.anchors, futures, mask)

    def kmeans_loss(self, futures: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(L_k-means, labels). Also updates the usage EMA when training."""
        d = self.distances(futures, mask)
        labels = d.detach().argmin(dim=1)
        loss = d.gather(1, labels[:, None]).mean()
        if self.training:
            with torch.no_grad():
                share = torch.bincount(labels, minlength=self.num_anchors).to(self.usage.dtype) / max(len(labels), 1)
                self.usage.mul_(self.usage_decay).add_((1 - self.usage_decay) * share)
        return loss, labels

    @torch.no_grad()
    def initialise_from(self, futures: torch.Tensor, iterations: int = 50, seed: int = 0) -> None:
        """Set the anchors to K-means centres of futures (N, T, 2) [m] (complete futures only)."""
        k = self.num_anchors
        if futures.ndim != 3 or futures.shape[1:] != self.anchors.shape[1:]:
            raise ValueError(f"initialise_from expects futures (N, {self.anchors.shape[1]}, 2), got {tuple(futures.shape)}")
        if len(futures) < k:
            raise ValueError(f"K-means of {k} anchors needs at least {k} futures, got {len(futures)}")
        points = futures.flatten(1).double()
        gen = torch.Generator().manual_seed(seed)
        centres = points[torch.randint(len(points), (1,), generator=gen)]
        for _ in range(1, k):  # k-means++: each new centre drawn in proportion to the squared distance
            nearest = torch.cdist(points, centres).min(dim=1).values.pow(2)
            centres = torch.cat([centres, points[torch.multinomial(nearest / nearest.sum(), 1, generator=gen)]])
        for _ in range(iterations):
            labels = torch.cdist(points, centres).argmin(dim=1)
            sums = torch.zeros_like(centres).index_add_(0, labels, points)
            counts = torch.bincount(labels, minlength=k).to(points.dtype)
            moved = torch.where(counts[:, None] > 0, sums / counts.clamp(min=1)[:, None], centres)
            if torch.allclose(moved, centres):
                break
            centres = moved
        self.anchors.copy_(centres.view_as(self.anchors).to(self.anchors.dtype))
        self.usage.fill_(1.0 / k)

    @torch.no_grad()
    def reseed_dead(self, futures: torch.Tensor, min_usage: float | None = None) -> int:
        """Move anchors whose usage fell below min_usage (default: a tenth of uniform) onto the batch
        futures farthest from all anchors. Returns how many were moved."""
        threshold = (0.1 / self.num_anchors) if min_usage is None else min_usage
        dead = torch.nonzero(self.usage < threshold).flatten()
        if len(dead) == 0 or len(futures) == 0:
            return 0
        far = self.distances(futures).min(dim=1).values.argsort(descending=True)
        count = min(len(dead), len(far))
        self.anchors[dead[:count]] = futures[far[:count]].to(self.anchors.dtype)
        self.usage[dead[:count]] = 1.0 / self.num_anchors
        return count
