"""Winner-takes-all losses for multi-modal trajectories (MultiPath++ / SparseDrive practice)."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def average_displacement(modes: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """ADE (..., M) [m] of modes (..., M, T, 2) against target (..., T, 2) over valid steps mask (..., T)."""
    err = (modes - target.unsqueeze(-3)).norm(dim=-1)  # (..., M, T)
    if mask is None:
        return err.mean(-1)
    m = mask.unsqueeze(-2).to(err.dtype)
    return (err * m).sum(-1) / m.sum(-1).clamp(min=1.0)


def winner_takes_all(modes: torch.Tensor, logits: torch.Tensor, target: torch.Tensor,
                     mask: torch.Tensor | None = None,
                     weight: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(regression loss, classification loss, winner index).

    modes: (N, M, T, 2); logits: (N, M); target: (N, T, 2); mask: (N, T) bool. Only the mode nearest
    to the target (by ADE) is regressed (L1 over valid steps); the scores learn to pick it (cross-entropy).
    Rows without any valid step contribute nothing. weight: (N,) per-row factors of both losses
    (default 1); the losses stay means over the rows with a valid step, so that a weight scales a
    row's contribution instead of renormalising the others.
    """
    ade = average_displacement(modes, target, mask)
    winner = ade.detach().argmin(dim=-1)
    chosen = modes[torch.arange(len(modes)), winner]  # (N, T, 2)
    l1 = (chosen - target).abs().sum(-1)  # (N, T)
    valid = torch.ones_like(l1, dtype=torch.bool) if mask is None else mask
    rows = valid.any(-1)
    if not rows.any():
        zero = modes.sum() * 0.0
        return zero, zero + logits.sum() * 0.0, winner
    reg = (l1 * valid).sum(-1)[rows] / valid.sum(-1)[rows].clamp(min=1)
    if weight is None:
        return reg.mean(), F.cross_entropy(logits[rows], winner[rows]), winner
    w = weight[rows].to(reg.dtype)
    cls = F.cross_entropy(logits[rows], winner[rows], reduction="none")
    return (w * reg).mean(), (w * cls).mean(), winner
