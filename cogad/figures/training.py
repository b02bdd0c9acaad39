"""Learning curves of a training run, from the history its checkpoint carries."""
from __future__ import annotations

import os
import uuid
from pathlib import Path


def plot_learning_curves(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Training loss (mean over each validation interval), validation L2 (ST-P3, 1/2/3 s), intent
    top-1 and the learning rate, against the optimiser step. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    steps = [h["step"] for h in history]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    if any("train_total" in h for h in history):
        axes[0].plot(steps, [h.get("train_total", float("nan")) for h in history], "o-", label="total")
        axes[0].plot(steps, [h.get("train_plan_reg", float("nan")) for h in history], "o-", label="plan regression (L1 m)")
        axes[0].legend(fontsize=8)
    axes[0].set_title("training loss (interval mean)")
    for k, colour in zip((1, 2, 3), ("tab:green", "tab:orange", "tab:red")):
        axes[1].plot(steps, [h[f"l2_{k}s"] for h in history], "o-", color=colour, label=f"L2 {k} s")
    axes[1].set_title("validation L2, ST-P3 protocol [m]")
    axes[1].legend(fontsize=8)
    axes[2].plot(steps, [h["intent_top1"] for h in history], "o-", label="top-1")
    axes[2].plot(steps, [h["intent_top3"] for h in history], "o-", label="top-3")
    axes[2].set_title("validation intent accuracy")
    axes[2].legend(fontsize=8)
    axes[3].plot(steps, [h.get("lr", float("nan")) for h in history], "o-")
    axes[3].set_title("learning rate at validation")
    for ax in axes:
        ax.set_xlabel("optimiser step")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path
