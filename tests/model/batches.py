"""Random but well-formed DrivingBatch tensors for model tests (no simulator needed)."""
from __future__ import annotations

import torch

from cogad.model.config import ModelConfig
from cogad.dataset.loader import DrivingBatch
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M


def random_batch(config: ModelConfig, batch: int = 2, agents: int = 5, elements: int = 6, seed: int = 0) -> DrivingBatch:
    gen = torch.Generator().manual_seed(seed)
    t = config.future_steps
    raster = (torch.rand(batch, config.raster_channels, *config.raster_hw, generator=gen) > 0.9).float()
    speed = 5 + 20 * torch.rand(batch, generator=gen)
    steps = torch.arange(1, t + 1) * 0.5
    ego_future = torch.zeros(batch, t, 3)
    ego_future[..., 0] = speed[:, None] * steps
    ego_future[..., 1] = (torch.rand(batch, 1, generator=gen) - 0.5) * 4 * steps / steps[-1]
    # the route bends gently left or right from the ego's lane
    distances = torch.tensor(ROUTE_POINT_DISTANCES_M)
    route_points = torch.stack([distances.repeat(batch, 1), 0.01 * torch.randn(batch, 1, generator=gen) * distances ** 2], -1)
    agent_xy = (torch.rand(batch, agents, 2, generator=gen) - 0.5) * torch.tensor([50.0, 25.0])
    agent_speed = 20 * torch.rand(batch, agents, generator=gen)
    agent_rows = torch.zeros(batch, agents, 7)
    agent_rows[..., :2] = agent_xy
    agent_rows[..., 3:5] = torch.tensor([5.0, 2.0])
    agent_rows[..., 5] = agent_speed
    agent_future = torch.zeros(batch, agents, t, 3)
    agent_future[..., 0] = agent_xy[..., None, 0] + agent_speed[..., None] * steps
    agent_future[..., 1] = agent_xy[..., None, 1]
    lines = torch.linspace(-25, 25, 20)
    map_points = torch.zeros(batch, elements, 20, 2)
    map_points[..., 0] = lines
    map_points[..., 1] = torch.arange(elements, dtype=torch.float32)[:, None] * 3.5 - 8
    agents_mask = torch.zeros(batch, agents, dtype=torch.bool)
    agents_mask[:, :3] = True
    map_mask = torch.zeros(batch, elements, dtype=torch.bool)
    map_mask[:, :4] = True
    return DrivingBatch(
        raster=raster, command=torch.randint(0, 3, (batch,), generator=gen),
        route_points=route_points, ego_future=ego_future,
        ego_future_mask=torch.ones(batch, t, dtype=torch.bool), ego_state=torch.stack([speed, torch.randn(batch, generator=gen), 0.1 * torch.randn(batch, generator=gen)], 1),
        agents=agent_rows, agents_mask=agents_mask, agents_nearby_mask=agents_mask.clone(), agent_future=agent_future,
        agent_future_mask=torch.ones(batch, agents, t, dtype=torch.bool), map_points=map_points,
        map_classes=torch.randint(0, 3, (batch, elements), generator=gen), map_mask=map_mask,
        scene=torch.zeros(batch, dtype=torch.long), seed=torch.zeros(batch, dtype=torch.long), time_s=torch.zeros(batch))


def tiny_config(**overrides) -> ModelConfig:
    """A small_config shrunk further so that a contract test runs in well under a second."""
    from cogad.model.config import small_config

    values = dict(dim=32, heads=4, bev_h=12, bev_w=8, agent_queries=6, map_elements=6, map_points=5, num_intents=8,
                  num_modes=3)
    values.update(overrides)
    return small_config(**values)


def negligible_fine_tune(data, folder, config: ModelConfig, init_from):
    """The network of `config` fine-tuned from the checkpoint init_from for one step at a negligible
    learning rate, loaded back: what differs from the checkpoint is what adding an option did, not
    the optimiser."""
    from cogad.model.checkpoint import load_model
    from cogad.training.trainer import TrainConfig, train

    train(data, folder, config,
          TrainConfig(epochs=1, batch_size=4, max_samples_per_epoch=4, max_val_samples=4, num_workers=0, lr=1e-12,
                      anchor_lr=1e-12, warmup_steps=1),
          progress=False, init_from=init_from)
    tuned, _ = load_model(folder / "final")
    return tuned
