"""VAD's planning constraint losses: keep planned trajectories away from predicted agents, inside the
predicted road boundary, and aligned with the predicted lanes.

All three read the network's own (detached) perception, as VAD does, so they shape the planner
without pulling the perception heads toward convenient answers. Thresholds are VAD's
(docs/metrics.md lists them). Plans are (B, N, T, 2) [m] in the ego frame at t0: N candidate trajectories
per sample (the caller decides which).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class ConstraintThresholds:
    """collision_lateral_m / collision_longitudinal_m: VAD's agent box around the ego; agent_score:
    detection confidence below which an agent is ignored; boundary_m: distance to a road boundary
    below which the plan is penalised; lane_m: how near a lane line must be to set the direction;
    min_step_m: steps shorter than this carry no heading (a standing ego has no direction)."""

    collision_lateral_m: float = 1.5
    collision_longitudinal_m: float = 3.0
    agent_score: float = 0.5
    map_score: float = 0.5
    boundary_m: float = 1.0
    lane_m: float = 2.0
    min_step_m: float = 1.0


def agent_collision_loss(plans: torch.Tensor, agent_futures: torch.Tensor, agent_scores: torch.Tensor,
                         th: ConstraintThresholds = ConstraintThresholds()) -> torch.Tensor:
    """Mean hinge penalty on plans (B, N, T, 2) coming within VAD's box of confident agents.

    agent_futures: (B, A, T, 2) [m] each agent's most likely forecast; agent_scores: (B, A).
    Inside the lateral band the longitudinal gap is pushed above collision_longitudinal_m, and inside
    the longitudinal band the lateral gap above collision_lateral_m.
    """
    gap = (plans[:, :, None] - agent_futures[:, None]).abs()  # (B, N, A, T, 2)
    lon, lat = gap[..., 0], gap[..., 1]
    confident = (agent_scores >= th.agent_score)[:, None, :, None].to(plans.dtype)
    lon_pen = torch.relu(th.collision_longitudinal_m - lon) * (lat < th.collision_lateral_m)
    lat_pen = torch.relu(th.collision_lateral_m - lat) * (lon < th.collision_longitudinal_m)
    return ((lon_pen + lat_pen) * confident).sum(2).mean()


def _segments(points: torch.Tensor, keep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Polylines (B, E, P, 2) -> segment starts and ends (B, S, 2) and validity (B, S), S = E*(P-1)."""
    start = points[:, :, :-1].flatten(1, 2)
    end = points[:, :, 1:].flatten(1, 2)
    valid = keep[:, :, None].expand(-1, -1, points.shape[2] - 1).flatten(1, 2)
    return start, end, valid


def _point_segment(points: torch.Tensor, start: torch.Tensor, end: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Distance (B, N, T, S) from points (B, N, T, 2) to segments (B, S, 2), and the segments'
    unit directions (B, S, 2)."""
    seg = end - start
    length2 = seg.pow(2).sum(-1).clamp(min=1e-6)
    rel = points[:, :, :, None] - start[:, None, None]  # (B, N, T, S, 2)
    t = ((rel * seg[:, None, None]).sum(-1) / length2[:, None, None]).clamp(0.0, 1.0)
    closest = start[:, None, None] + t[..., None] * seg[:, None, None]
    return (points[:, :, :, None] - closest).norm(dim=-1), seg / length2.sqrt()[..., None]


def _crosses(p0: torch.Tensor, p1: torch.Tensor, start: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
    """Whether plan steps p0->p1 (B, N, T, 2) properly intersect segments (B, S, 2): (B, N, T, S)."""
    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    a, b = p0[:, :, :, None], p1[:, :, :, None]
    c, d = start[:, None, None], end[:, None, None]
    return (orient(a, b, c) * orient(a, b, d) < 0) & (orient(c, d, a) * orient(c, d, b) < 0)


def _with_origin(plans: torch.Tensor) -> torch.Tensor:
    """Plan points preceded by the ego's position now, (B, N, T + 1, 2)."""
    return torch.cat([plans.new_zeros(plans.shape[:2] + (1, 2)), plans], 2)


def boundary_loss(plans: torch.Tensor, boundary_points: torch.Tensor, boundary_keep: torch.Tensor,
                  th: ConstraintThresholds = ConstraintThresholds()) -> torch.Tensor:
    """Penalty relu(boundary_m - distance) on every plan point (B, N, T, 2) near a road boundary
    polyline (B, E, P, 2) kept by boundary_keep (B, E). As in VAD the penalty stops once the plan has
    crossed a boundary: beyond it, pulling toward the line would pull toward the road the wrong way."""
    start, end, valid = _segments(boundary_points, boundary_keep)
    if not valid.any():
        return plans.sum() * 0.0
    dist, _ = _point_segment(plans, start, end)
    dist = dist.masked_fill(~valid[:, None, None], float("inf")).min(-1).values  # (B, N, T)
    path = _with_origin(plans)
    crossed = (_crosses(path[:, :, :-1], path[:, :, 1:], start, end) & valid[:, None, None]).any(-1)
    before_crossing = crossed.cumsum(-1) == 0
    return (torch.relu(th.boundary_m - dist) * before_crossing).mean()


def lane_direction_loss(plans: torch.Tensor, lane_points: torch.Tensor, lane_keep: torch.Tensor,
                        th: ConstraintThresholds = ConstraintThresholds()) -> torch.Tensor:
    """|heading difference| between each plan step and the nearest lane line within lane_m, wrapped to
    +-pi/2 since a painted line has no direction. Steps shorter than min_step_m are ignored."""
    start, end, valid = _segments(lane_points, lane_keep)
    if not valid.any():
        return plans.sum() * 0.0
    path = _with_origin(plans)
    step = path[:, :, 1:] - path[:, :, :-1]  # (B, N, T, 2)
    dist, direction = _point_segment(plans, start, end)
    dist = dist.masked_fill(~valid[:, None, None], float("inf"))
    nearest_d, nearest = dist.min(-1)  # (B, N, T)
    lane_dir = torch.gather(direction[:, None, None].expand(-1, *nearest.shape[1:], -1, -1), 3,
                            nearest[..., None, None].expand(-1, -1, -1, 1, 2)).squeeze(3)
    step_len = step.norm(dim=-1)
    diff = torch.atan2(step[..., 1], step[..., 0]) - torch.atan2(lane_dir[..., 1], lane_dir[..., 0])
    diff = torch.remainder(diff + torch.pi / 2, torch.pi) - torch.pi / 2  # lines have no direction
    active = (nearest_d < th.lane_m) & (step_len >= th.min_step_m)
    return (diff.abs() * active).sum() / active.sum().clamp(min=1)
