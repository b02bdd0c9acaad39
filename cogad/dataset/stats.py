"""`cogad data stats`: counts per scene and command, speed and curvature distributions."""
from __future__ import annotations

import numpy as np

from cogad.sim.commands import COMMAND_NAMES
from cogad.sim.scenes import SCENES
from cogad.dataset.shards import ShardReader


def future_curvature(ego_future: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean curvature [1/m] of each ego future (N, T, 3): heading change over path length (0 when static)."""
    xy = np.concatenate([np.zeros((len(ego_future), 1, 2)), ego_future[..., :2]], axis=1)
    length = np.linalg.norm(np.diff(xy, axis=1), axis=-1).sum(axis=1)
    last = np.where(mask.any(axis=1), mask.shape[1] - 1 - np.argmax(mask[:, ::-1], axis=1), 0)
    yaw = ego_future[np.arange(len(ego_future)), last, 2]
    return np.where(length > 1.0, yaw / np.maximum(length, 1e-6), 0.0)


def split_stats(reader: ShardReader) -> dict:
    scene = reader.column("scene").astype(int)
    command = reader.column("command").astype(int)
    speed = reader.column("ego_state")[:, 0] if len(reader) else np.zeros(0)
    curvature = future_curvature(reader.column("ego_future"), reader.column("ego_future_mask")) if len(reader) else np.zeros(0)
    table = {name: {c: int(np.sum((scene == i) & (command == j))) for j, c in enumerate(COMMAND_NAMES)}
             for i, name in enumerate(SCENES) if np.any(scene == i)}
    quantiles = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
    return {
        "samples": len(reader),
        "scene_by_command": table,
        "speed_quantiles_mps": dict(zip(map(str, quantiles), np.quantile(speed, quantiles).round(3).tolist())) if len(speed) else {},
        "curvature_quantiles_per_m": dict(zip(map(str, quantiles), np.quantile(curvature, quantiles).round(4).tolist())) if len(curvature) else {},
        "speed_histogram": np.histogram(speed, bins=8)[0].tolist() if len(speed) else [],
    }


def format_stats(split: str, stats: dict) -> str:
    out = [f"split {split}: {stats['samples']} samples"]
    header = f"  {'scene':<14}" + "".join(f"{c:>10}" for c in COMMAND_NAMES) + f"{'total':>10}"
    out.append(header)
    for scene, row in stats["scene_by_command"].items():
        out.append(f"  {scene:<14}" + "".join(f"{row[c]:>10}" for c in COMMAND_NAMES) + f"{sum(row.values()):>10}")
    if stats["speed_quantiles_mps"]:
        out.append("  ego speed [m/s]   quantiles " + "  ".join(f"q{k}={v}" for k, v in stats["speed_quantiles_mps"].items()))
        out.append("  curvature [1/m]   quantiles " + "  ".join(f"q{k}={v}" for k, v in stats["curvature_quantiles_per_m"].items()))
    return "\n".join(out)
