"""A standard safety-layer scene: a four-lane highway with traffic around the ego, 30 intents x 6
modes of candidates and agents with 6 forecast modes each. Seeded; used by the safety benchmark and
its tests."""
from __future__ import annotations

import numpy as np

from cogad.safety.types import Candidates, EgoState, PredictedAgents

LANE_WIDTH = 3.7


def highway_scene(seed: int = 0, agents: int = 50, intents: int = 30, modes: int = 6, steps: int = 6, dt: float = 0.5,
                  ego_speed: float = 22.0) -> tuple[Candidates, PredictedAgents, EgoState]:
    rng = np.random.default_rng(seed)
    t = np.arange(1, steps + 1) * dt
    # candidates: intents spread over lateral goals (-1..+1 lane) and end speeds; modes perturb them
    goal_y = rng.uniform(-1.2, 1.2, intents) * LANE_WIDTH
    end_speed = np.clip(ego_speed + rng.uniform(-5, 5, intents), 0, 35)
    way = np.zeros((intents, modes, steps, 2))
    for i in range(intents):
        for m in range(modes):
            v_end = end_speed[i] + rng.normal(0, 1.0)
            speeds = ego_speed + (v_end - ego_speed) * t / t[-1]
            x = np.cumsum(speeds * dt)
            blend = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / t[-1], 0, 1))
            y = (goal_y[i] + rng.normal(0, 0.3)) * blend
            way[i, m] = np.stack([x, y], -1)
    intent_p = rng.dirichlet(np.ones(intents))
    mode_p = rng.dirichlet(np.ones(modes), intents)
    candidates = Candidates.from_grid(way, intent_p, mode_p, dt)
    # agents: in lanes -2..+1 around the ego, spaced along the road, none overlapping the ego now
    boxes, futures = [], []
    while len(boxes) < agents:
        lane = rng.integers(-2, 2)
        x0 = rng.uniform(-90, 200)
        y0 = lane * LANE_WIDTH + rng.normal(0, 0.2)
        if abs(y0) < 2.5 and -25 < x0 < 40:  # the ego's own lane keeps its gaps ahead and behind
            continue
        if any(abs(x0 - b[0]) < 7 and abs(y0 - b[1]) < 2.0 for b in boxes):
            continue
        v = float(np.clip(ego_speed + rng.normal(0, 3.0), 10, 32))
        boxes.append([x0, y0, rng.normal(0, 0.02), rng.uniform(4.5, 5.5), rng.uniform(1.8, 2.1)])
        f = np.zeros((modes, steps, 3))
        for k in range(modes):
            vk = v + rng.normal(0, 1.0)
            dy = (LANE_WIDTH * rng.choice([-1.0, 1.0]) if k == modes - 1 else 0.0) * (0.5 - 0.5 * np.cos(np.pi * t / t[-1]))
            f[k, :, 0] = x0 + vk * t
            f[k, :, 1] = y0 + dy
            f[k, :, 2] = np.gradient(dy, dt) / max(vk, 1.0)
        futures.append(f)
    agents_ = PredictedAgents(np.array(boxes), rng.uniform(0.5, 1.0, agents), np.zeros(agents, int),
                              np.array(futures), np.tile(np.r_[np.full(modes - 1, 0.9 / (modes - 1)), 0.1], (agents, 1)), dt)
    return candidates, agents_, EgoState(speed=ego_speed, accel=0.0)
