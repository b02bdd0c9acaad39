"""Hungarian matching between set predictions and padded ground truth (DETR / MapTR practice)."""
from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def hungarian_match(cost: torch.Tensor, target_mask: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per batch element, (prediction indices, target indices) of the minimum-cost assignment.

    cost: (B, Q, T) matching cost of each prediction to each target; target_mask: (B, T) valid targets.
    """
    out = []
    cost_np = cost.detach().float().cpu().numpy()
    valid_np = target_mask.cpu().numpy()
    for b in range(cost.shape[0]):
        targets = np.flatnonzero(valid_np[b])
        if len(targets) == 0:
            empty = torch.zeros(0, dtype=torch.long, device=cost.device)
            out.append((empty, empty))
            continue
        rows, cols = linear_sum_assignment(cost_np[b][:, targets])
        out.append((torch.as_tensor(rows, dtype=torch.long, device=cost.device),
                    torch.as_tensor(targets[cols], dtype=torch.long, device=cost.device)))
    return out
