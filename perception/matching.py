"""Hungarian matching between set predictions and padded ground truth (DETR / MapTR practice)."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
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


def object_probability(logits: torch.Tensor) -> torch.Tensor:
    """(..., Q) probability of any real class, from logits (..., Q, C + 1) whose last class is 'nothing'."""
    return 1.0 - logits.softmax(-1)[..., -1]


def clamp_classes(classes: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """Target class ids as long, inside the real classes of logits (..., C + 1)."""
    return classes.long().clamp(0, logits.shape[-1] - 2)


def class_cost(logits: torch.Tensor, target_classes: torch.Tensor) -> torch.Tensor:
    """DETR's class term (B, Q, T) of the matching cost: minus the predicted probability of each
    target's class. logits (B, Q, C + 1); target_classes (B, T) long."""
    prob = logits.softmax(-1)
    return -prob.gather(-1, target_classes[:, None, :].expand(-1, prob.shape[1], -1))


def set_classification_loss(logits: torch.Tensor, matches: list[tuple[torch.Tensor, torch.Tensor]],
                            target_classes: torch.Tensor, no_object_weight: float) -> torch.Tensor:
    """Cross-entropy over every query: matched queries learn their target's class, the rest learn
    'nothing', down-weighted by no_object_weight as DETR does."""
    num_classes = logits.shape[-1] - 1
    target = torch.full(logits.shape[:2], num_classes, dtype=torch.long, device=logits.device)
    for b, (qi, ti) in enumerate(matches):
        target[b, qi] = target_classes[b, ti]
    weight = torch.ones(num_classes + 1, device=logits.device)
    weight[-1] = no_object_weight
    return F.cross_entropy(logits.flatten(0, 1), target.flatten(), weight=weight)
