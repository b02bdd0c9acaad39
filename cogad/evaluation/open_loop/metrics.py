"""Open-loop planning metrics under the two protocols the field uses (docs/metrics.md).

ST-P3 / VAD: only samples whose T future steps all exist; the value at k s is the mean of the
per-step values over the first 2k steps (at 2 Hz). UniAD: every sample, a missing step counts 0, and
the value at k s is the one at step 2k. Collisions are box overlaps between the planned ego box and
the ground-truth agents' future boxes; under ST-P3 a step counts only where the ground-truth ego box
is itself collision-free.

The boxes are this domain's, not nuScenes': the ego is the simulator's car (5 x 2 m, centred on the
waypoint, which is highway-env's vehicle position) turned along the planned path's heading, where
VAD's code puts nuScenes' 4.084 x 1.85 m box 0.5 m ahead of the waypoint, unrotated; and the agents
are every one recorded within 200 m at t0 (agents_nearby_mask), not only those inside the BEV.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cogad.perception.columns import AgentColumn
from cogad.safety.geometry import boxes_may_touch
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE

EGO_LENGTH_M, EGO_WIDTH_M = HIGHWAY_ENV_VEHICLE.length, HIGHWAY_ENV_VEHICLE.width
# below this displacement between waypoints the heading is kept from before (a stopped plan)
HEADING_MIN_STEP_M = 0.1
HORIZONS_S = (1, 2, 3)
STEPS_PER_S = 2
PROTOCOLS = ("stp3", "uniad")


def l2_per_step(plan: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N, T) distances [m] between plans (N, T, 2) and ground truth (N, T, 2)."""
    return np.linalg.norm(plan - truth, axis=-1)


def at_horizons(per_step: np.ndarray, mask: np.ndarray, protocol: str) -> dict[str, float]:
    """Reduce per-step values (N, T) with validity mask (N, T) to {'1s', '2s', '3s', 'avg'} under a protocol."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose one of {PROTOCOLS}")
    out = {}
    if protocol == "stp3":
        full = mask.all(-1)
        for k in HORIZONS_S:
            n = STEPS_PER_S * k
            out[f"{k}s"] = float(per_step[full, :n].mean()) if full.any() and per_step.shape[1] >= n else float("nan")
    else:
        values = np.where(mask, per_step, 0.0)
        for k in HORIZONS_S:
            n = STEPS_PER_S * k
            out[f"{k}s"] = float(values[:, n - 1].mean()) if len(values) and values.shape[1] >= n else float("nan")
    out["avg"] = float(np.mean([out[f"{k}s"] for k in HORIZONS_S]))
    return out


def path_headings(plan: np.ndarray) -> np.ndarray:
    """(N, T) heading [rad] of plans (N, T, 2) that start at the ego (origin, heading 0): the direction
    from the previous waypoint, kept where the step is shorter than HEADING_MIN_STEP_M."""
    previous = np.concatenate([np.zeros_like(plan[:, :1]), plan[:, :-1]], axis=1)
    step = plan - previous
    heading = np.zeros(plan.shape[:2])
    last = np.zeros(len(plan))
    for k in range(plan.shape[1]):
        moving = np.linalg.norm(step[:, k], axis=-1) >= HEADING_MIN_STEP_M
        last = np.where(moving, np.arctan2(step[:, k, 1], step[:, k, 0]), last)
        heading[:, k] = last
    return heading


def collision_per_step(plan: np.ndarray, agents: np.ndarray, agent_future: np.ndarray,
                       agent_future_mask: np.ndarray) -> np.ndarray:
    """(N, T) bool: the ego box at each planned waypoint overlaps a ground-truth agent's box then.

    plan: (N, T, 2); agents: (N, A, 7) [x, y, yaw, length, width, speed, class] (sizes used);
    agent_future: (N, A, T, 3) [x, y, yaw]; agent_future_mask: (N, A, T) (missing = absent).
    """
    centre = plan[:, None]  # (N, 1, T, 2)
    heading = path_headings(plan)[:, None]  # (N, 1, T)
    length = agents[:, :, None, AgentColumn.LENGTH]
    width = agents[:, :, None, AgentColumn.WIDTH]
    hit = boxes_may_touch(centre, heading, EGO_LENGTH_M, EGO_WIDTH_M, agent_future[..., :2], agent_future[..., 2],
                          length, width) & agent_future_mask  # (N, A, T)
    return hit.any(1)


@dataclass(frozen=True)
class OpenLoopInputs:
    """Numpy arrays for N samples: plan (N, T, 2) and the ground truth of DrivingSample."""

    plan: np.ndarray
    ego_future: np.ndarray
    ego_future_mask: np.ndarray
    agents: np.ndarray
    agent_future: np.ndarray
    agent_future_mask: np.ndarray


def open_loop_metrics(x: OpenLoopInputs, protocols: tuple[str, ...] = PROTOCOLS) -> dict[str, dict[str, dict[str, float]]]:
    """{protocol: {'l2_m': {...}, 'collision_pct': {...}}} for each of `protocols` (both by default)."""
    truth = x.ego_future[..., :2]
    l2 = l2_per_step(x.plan, truth)
    result = {}
    for protocol in protocols:
        present = x.agent_future_mask
        if protocol == "uniad":  # UniAD's occupancy holds vehicles only
            present = present & (x.agents[..., AgentColumn.CLASS] == 0)[..., None]
        plan_hit = collision_per_step(x.plan, x.agents, x.agent_future, present)
        truth_hit = collision_per_step(truth, x.agents, x.agent_future, present)
        # ST-P3 ignores steps where the recorded ego itself overlaps an agent (label noise)
        counted = x.ego_future_mask & ~truth_hit if protocol == "stp3" else x.ego_future_mask
        col = at_horizons(plan_hit.astype(float) * counted, x.ego_future_mask, protocol)
        result[protocol] = {"l2_m": at_horizons(l2, x.ego_future_mask, protocol),
                            "collision_pct": {k: 100.0 * v for k, v in col.items()}}
    return result
