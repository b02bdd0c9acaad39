"""The route frame: (along, left of) the route points' polyline into the ego frame and back. The
identity on a straight route ahead, the route points themselves at their distances, continuous through
the vertices, inverted by from_ego, finite where route points coincide, and bad shapes refused."""
import math

import pytest
import torch

from cogad.trajectory_planner.route_frame import from_ego, to_ego

RADIUS_M = 20.0  # a roundabout's ring


def _left_bend(radius: float = RADIUS_M) -> torch.Tensor:
    """Route points 10, 20, 40 and 60 m along a left-hand circle through the ego (1, 4, 2)."""
    return torch.tensor([[[radius * math.sin(s / radius), radius * (1 - math.cos(s / radius))]
                          for s in (10.0, 20.0, 40.0, 60.0)]])


def test_on_a_straight_route_ahead_the_route_frame_is_the_ego_frame():
    straight = torch.tensor([[[10.0, 0.0], [20.0, 0.0], [40.0, 0.0], [60.0, 0.0]]])
    plans = torch.randn(1, 30, 6, 2, generator=torch.Generator().manual_seed(0)) * 40.0
    torch.testing.assert_close(to_ego(plans, straight), plans, atol=1e-5, rtol=0.0)
    torch.testing.assert_close(from_ego(plans, straight), plans, atol=1e-5, rtol=0.0)


def test_a_plan_on_the_route_passes_through_the_route_points():
    route = _left_bend()
    chords = torch.cat([torch.zeros(1, 1, 2), route], 1).diff(dim=1).norm(dim=-1).cumsum(1)  # (1, 4)
    on_route = torch.stack([chords, torch.zeros_like(chords)], -1)
    torch.testing.assert_close(to_ego(on_route, route), route, atol=1e-4, rtol=0.0)
    # an offset to the left moves a point towards the bend's centre (0, radius)
    left = to_ego(on_route + torch.tensor([0.0, 2.0]), route)
    centre = torch.tensor([0.0, RADIUS_M])
    assert ((left - centre).norm(dim=-1) < (route - centre).norm(dim=-1)).all()


@pytest.mark.parametrize("offset", [-3.5, 0.0, 1.5, 4.0])
def test_from_ego_inverts_to_ego_through_the_bend(offset):
    route = _left_bend()
    s = torch.linspace(-5.0, 90.0, 200)
    plans = torch.stack([s, torch.full_like(s, offset)], -1)[None]
    torch.testing.assert_close(from_ego(to_ego(plans, route), route), plans, atol=0.01, rtol=0.0)


def test_an_offset_plan_bends_through_the_vertices_without_a_jump():
    route = _left_bend()
    s = torch.linspace(0.0, 70.0, 7001)  # 1 cm apart
    points = to_ego(torch.stack([s, torch.full_like(s, 3.0)], -1)[None], route)[0]
    steps = points.diff(dim=0).norm(dim=-1)
    # 3 m left of a 20 m circle: 0.85 of the distance along it, never a jump at a vertex
    assert steps.max() < 0.0101 and steps.min() > 0.0075


def test_route_points_that_coincide_at_a_road_end_keep_the_frame_finite():
    route = torch.tensor([[[10.0, 0.0], [20.0, 0.0], [20.0, 0.0], [20.0, 0.0]]])
    plans = torch.tensor([[[5.0, 1.0], [25.0, -1.0], [80.0, 2.0]]])
    mapped = to_ego(plans, route)
    assert torch.isfinite(mapped).all()
    # beyond the road's end the path goes on straight in the last usable heading
    torch.testing.assert_close(mapped, plans, atol=1e-5, rtol=0.0)
    torch.testing.assert_close(from_ego(mapped, route), plans, atol=1e-4, rtol=0.0)


def test_shapes_that_do_not_fit_are_refused_by_name():
    with pytest.raises(ValueError, match="to_ego expects"):
        to_ego(torch.zeros(2, 6, 2), torch.zeros(1, 4, 2))
    with pytest.raises(ValueError, match="from_ego expects"):
        from_ego(torch.zeros(1, 6, 3), torch.zeros(1, 4, 2))
