"""Intent accuracy: how often the intent head ranks the nearest anchor to the true future first, or
among its first three."""
from __future__ import annotations

import torch


class IntentAccuracy:
    def __init__(self):
        self.top1 = self.top3 = self.samples = 0

    @torch.no_grad()
    def add(self, intent_logits: torch.Tensor, labels: torch.Tensor, has_future: torch.Tensor) -> torch.Tensor:
        """intent_logits (B, I); labels (B,) nearest-anchor index; has_future (B,) bool. Returns each
        sample's top-1 hit (B,) bool, for scores over a part of the samples."""
        ranked = intent_logits.argsort(-1, descending=True)
        top1 = ranked[:, 0] == labels
        self.top1 += int(top1[has_future].sum())
        self.top3 += int((ranked[:, :3] == labels[:, None]).any(-1)[has_future].sum())
        self.samples += int(has_future.sum())
        return top1

    def result(self) -> dict[str, float]:
        n = max(self.samples, 1)
        return {"top1": self.top1 / n, "top3": self.top3 / n, "samples": self.samples}
