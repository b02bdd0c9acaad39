"""The torch side of the data: a Dataset over shards and a typed batch."""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from cogad.dataset.sample import DrivingSample
from cogad.dataset.shards import ShardReader


@dataclass(frozen=True)
class DrivingBatch:
    """A batch of DrivingSample as tensors; shapes as DrivingSample with a leading batch axis B.

    raster is float32 in {0, 1}; masks are bool; command, map_classes, scene are int64.
    """

    raster: torch.Tensor
    command: torch.Tensor
    route_points: torch.Tensor
    ego_future: torch.Tensor
    ego_future_mask: torch.Tensor
    ego_state: torch.Tensor
    agents: torch.Tensor
    agents_mask: torch.Tensor
    agents_nearby_mask: torch.Tensor
    agent_future: torch.Tensor
    agent_future_mask: torch.Tensor
    map_points: torch.Tensor
    map_classes: torch.Tensor
    map_mask: torch.Tensor
    scene: torch.Tensor
    seed: torch.Tensor
    time_s: torch.Tensor

    @property
    def batch_size(self) -> int:
        return int(self.raster.shape[0])

    def to(self, device) -> "DrivingBatch":
        return DrivingBatch(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


_INT_FIELDS = {"command", "map_classes", "scene", "seed"}


def collate_samples(samples: list[DrivingSample]) -> DrivingBatch:
    values = {}
    for f in fields(DrivingBatch):
        stacked = np.stack([getattr(s, f.name) for s in samples])
        if f.name == "raster":
            values[f.name] = torch.from_numpy(stacked.astype(np.float32))
        elif f.name in _INT_FIELDS:
            values[f.name] = torch.from_numpy(stacked.astype(np.int64))
        else:
            values[f.name] = torch.from_numpy(np.ascontiguousarray(stacked))
    return DrivingBatch(**values)


class DrivingDataset(Dataset):
    """Samples of one split of a generated dataset folder (memory-mapped shards)."""

    def __init__(self, root: str | Path, split: str, verify: bool = False):
        self.reader = ShardReader(Path(root), split, verify=verify)

    def __len__(self) -> int:
        return len(self.reader)

    def __getitem__(self, index: int) -> DrivingSample:
        return self.reader[index]
