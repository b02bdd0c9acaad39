import math

import torch

from cogad.trajectory_planner.constraints import agent_collision_loss, boundary_loss, lane_direction_loss


def _plan(points):
    return torch.tensor(points, dtype=torch.float32)[None, None]  # (1, 1, T, 2)


def test_collision_loss_penalises_only_plans_inside_vads_box():
    plan = _plan([[5.0, 0.0], [10.0, 0.0]])
    near = torch.tensor([[[[11.0, 0.5], [11.0, 0.5]]]])  # (1, A=1, T, 2): 1 m ahead, 0.5 m aside at step 2
    far = torch.tensor([[[[11.0, 5.0], [11.0, 5.0]]]])
    conf = torch.ones(1, 1)
    assert agent_collision_loss(plan, near, conf) > 0
    assert agent_collision_loss(plan, far, conf) == 0
    assert agent_collision_loss(plan, near, torch.full((1, 1), 0.2)) == 0  # below the confidence threshold
    moved = plan.clone().requires_grad_(True)
    agent_collision_loss(moved, near, conf).backward()
    assert moved.grad[0, 0, 1, 0] > 0  # descent moves the waypoint back, away from the agent ahead


def test_boundary_loss_near_the_line_and_off_after_crossing():
    line = torch.stack([torch.linspace(-10, 40, 20), torch.full((20,), 1.5)], -1)[None, None]  # (1, 1, P, 2)
    keep = torch.ones(1, 1, dtype=torch.bool)
    near = _plan([[5.0, 1.0], [10.0, 1.0]])  # 0.5 m from the line: penalised 0.5 per point
    assert math.isclose(boundary_loss(near, line, keep).item(), 0.5, rel_tol=1e-4)
    crossed = _plan([[5.0, 3.0], [10.0, 1.2]])  # crosses at the first step: nothing counts after
    assert boundary_loss(crossed, line, keep).item() == 0.0
    assert boundary_loss(_plan([[5.0, -3.0], [10.0, -3.0]]), line, keep).item() == 0.0
    assert boundary_loss(near, line, torch.zeros(1, 1, dtype=torch.bool)).item() == 0.0


def test_lane_direction_loss_aligned_zero_perpendicular_half_pi():
    lane = torch.stack([torch.linspace(-10, 40, 20), torch.zeros(20)], -1)[None, None]
    keep = torch.ones(1, 1, dtype=torch.bool)
    assert lane_direction_loss(_plan([[5.0, 0.2], [10.0, 0.2]]), lane, keep).item() < 0.05
    # a line has no direction: driving against it is aligned too
    assert lane_direction_loss(_plan([[-5.0, 0.0], [-10.0, 0.0]]), lane, keep).item() < 1e-5
    across = lane_direction_loss(_plan([[0.0, 1.5], [0.0, 3.0]]), lane, torch.ones(1, 1, dtype=torch.bool))
    assert math.isclose(across.item(), math.pi / 2, rel_tol=1e-4)
    # a standing ego has no heading to compare
    assert lane_direction_loss(_plan([[0.1, 0.0], [0.2, 0.0]]), lane, keep).item() == 0.0
