"""Intent accuracy: how often the intent head ranks the nearest anchor to the true future first, or
among its first three."""
from __future__ import annotations

import torch


class IntentAccuracy:
    def __init__(self):
        self.top1 = self.top3 = self.samples = 0

    @torch.no_grad()
    def add(self, intent_logits: torch.Tensor, labels: torch.Tensor, has_future: torch.Tensor) -> None:
        """intent_logits (B, I); labels (B,) nearest-anchor index; has_future (B,) bool."""
        ranked = intent_logits.argsort(-1, descending=True)
        self.top1 += int((ranked[:, 0] == labels)[has_future].sum())
        self.top3 += int((ranked[:, :3] == labels[:, None]).any(-1)[has_future].sum())
        self.samples += int(has_future.sum())

    def result(self) -> dict[str, float]:
        n = max(self.samples, 1)
        return {"top1": self.top1 / n, "top3": self.top3 / n, "samples": self.samples}
