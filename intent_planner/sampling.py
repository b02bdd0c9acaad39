"""The paper's four inference modes: which intent and which trajectory mode to follow."""
from __future__ import annotations

from enum import Enum

import torch


class InferenceMode(str, Enum):
    DETERMINISTIC = "deterministic"  # most likely intent, most likely mode
    INTENT_SAMPLING = "intent-sampling"  # sampled intent, most likely mode
    TRAJECTORY_SAMPLING = "trajectory-sampling"  # most likely intent, sampled mode
    DUAL_SAMPLING = "dual-sampling"  # both sampled


def _pick(logits: torch.Tensor, sample: bool, temperature: float, generator: torch.Generator | None) -> torch.Tensor:
    if not sample:
        return logits.argmax(dim=-1)
    if temperature <= 0:
        raise ValueError(f"sampling temperature must be > 0, got {temperature}")
    probs = torch.softmax(logits / temperature, dim=-1)
    return torch.multinomial(probs, 1, generator=generator).squeeze(-1)


def select_plan(intent_logits: torch.Tensor, mode_logits: torch.Tensor, trajectories: torch.Tensor,
                mode: InferenceMode | str = InferenceMode.DETERMINISTIC, temperature: float = 1.0,
                generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(intent index (B,), mode index (B,), trajectory (B, T, 2)).

    intent_logits: (B, I); mode_logits: (B, I, M); trajectories: (B, I, M, T, 2). Sampling draws from
    softmax(logits / temperature); pass a seeded generator for reproducible draws.
    """
    mode = InferenceMode(mode)
    batch = torch.arange(intent_logits.shape[0], device=intent_logits.device)
    sample_intent = mode in (InferenceMode.INTENT_SAMPLING, InferenceMode.DUAL_SAMPLING)
    sample_mode = mode in (InferenceMode.TRAJECTORY_SAMPLING, InferenceMode.DUAL_SAMPLING)
    intent = _pick(intent_logits, sample_intent, temperature, generator)
    mode_index = _pick(mode_logits[batch, intent], sample_mode, temperature, generator)
    return intent, mode_index, trajectories[batch, intent, mode_index]
