"""The route frame: plans as distance along the route and offset to its left, mapped into the ego frame.

A network that regresses ego-frame waypoints has to learn the road's geometry from the raster to
follow a bend, and one that has not learnt it plans the same shape in every bend. With the option
`route_frame_plans`, the anchors and the trajectory head's modes are (s, d) [m] pairs instead: s
along the reference path, d to its left, and `to_ego` maps them into the ego frame. Frenet
coordinates are the usual frame of lattice and optimisation planners (Werling et al., Apollo's EM
planner); here the reference path is the route's polyline, the ego at the origin followed by the
route points (cogad.sim.commands.ROUTE_POINT_DISTANCES_M ahead along the route's lane centre), so
that a plan that keeps d at zero follows the route through the bend, whatever the raster shows, and
a lane change is an offset in d. On a straight route ahead the map is the identity.

The path's tangent turns linearly along each segment from one vertex's tangent (the mean of the two
segments meeting there) to the next, so that an offset plan bends smoothly through the vertices.
Before the ego and beyond the last point the path goes on straight. Every operation is a gather or
an elementwise one, so the map traces into ONNX.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

# a segment shorter than this [m] (route points that coincide at a road's end) takes the heading of
# the one before it
_DEGENERATE_SEGMENT_M = 0.1


def _path(route_points: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """route_points (B, K, 2) -> vertices (B, K+1, 2) from the origin, segment tangents (B, K, 2),
    segment lengths (B, K), the distance at each segment's start (B, K) and vertex tangents (B, K+1, 2)."""
    origin = route_points.new_zeros(route_points.shape[0], 1, 2)
    vertices = torch.cat([origin, route_points], dim=1)
    steps = vertices[:, 1:] - vertices[:, :-1]
    lengths = steps.norm(dim=-1)
    tangents = []
    previous = torch.zeros_like(steps[:, 0])
    previous[:, 0] = 1.0  # straight ahead, for a first segment of no length
    for k in range(steps.shape[1]):
        usable = lengths[:, k:k + 1] > _DEGENERATE_SEGMENT_M
        tangent = torch.where(usable, steps[:, k] / lengths[:, k:k + 1].clamp(min=_DEGENERATE_SEGMENT_M), previous)
        tangents.append(tangent)
        previous = tangent
    tangents = torch.stack(tangents, dim=1)
    starts = torch.cat([lengths.new_zeros(lengths.shape[0], 1), lengths.cumsum(1)[:, :-1]], dim=1)
    inner = tangents[:, :-1] + tangents[:, 1:]
    # a hairpin's opposite tangents cancel: the later one stands for the vertex
    inner = torch.where(inner.norm(dim=-1, keepdim=True) > 1e-3, inner, tangents[:, 1:])
    vertex_tangents = torch.cat([tangents[:, :1], F.normalize(inner, dim=-1), tangents[:, -1:]], dim=1)
    return vertices, tangents, lengths, starts, vertex_tangents


def _gather(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values (B, K, ...) at index (B, N) -> (B, N, ...)."""
    expanded = index.reshape(index.shape + (1,) * (values.ndim - 2)).expand(index.shape + values.shape[2:])
    return values.gather(1, expanded)


def _mapped(flat: torch.Tensor, path: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """(s, d) pairs flat (B, N, 2) on a _path -> ego-frame points (B, N, 2) and the path's unit
    tangent at each s (B, N, 2)."""
    vertices, tangents, lengths, starts, vertex_tangents = path
    s, d = flat[..., 0], flat[..., 1]
    # the segment holding s: the first before the ego, the last beyond the path's end
    segment = (s[..., None] >= starts[:, None, 1:]).sum(-1)
    along = s - _gather(starts, segment)
    position = _gather(vertices[:, :-1], segment) + along[..., None] * _gather(tangents, segment)
    fraction = (along / _gather(lengths, segment).clamp(min=_DEGENERATE_SEGMENT_M)).clamp(0.0, 1.0)[..., None]
    tangent = F.normalize(torch.lerp(_gather(vertex_tangents[:, :-1], segment),
                                     _gather(vertex_tangents[:, 1:], segment), fraction), dim=-1)
    normal = torch.stack([-tangent[..., 1], tangent[..., 0]], dim=-1)
    return position + d[..., None] * normal, tangent


def _check(points: torch.Tensor, route_points: torch.Tensor, name: str) -> None:
    if route_points.ndim != 3 or route_points.shape[-1] != 2 or points.shape[-1] != 2 \
            or points.shape[0] != route_points.shape[0]:
        raise ValueError(f"{name} expects points (B, ..., 2) and route points (B, K, 2) of one batch, got "
                         f"{tuple(points.shape)} and {tuple(route_points.shape)}")


def to_ego(plans: torch.Tensor, route_points: torch.Tensor) -> torch.Tensor:
    """plans (B, ..., 2) [m] as (s along the route, d to its left) -> (B, ..., 2) [m] ego frame;
    route_points (B, K, 2) [m] ego frame, in order along the route."""
    _check(plans, route_points, "to_ego")
    mapped, _ = _mapped(plans.reshape(plans.shape[0], -1, 2), _path(route_points))
    return mapped.reshape(plans.shape)


def from_ego(points: torch.Tensor, route_points: torch.Tensor, refinements: int = 8) -> torch.Tensor:
    """points (B, ..., 2) [m] ego frame -> (s, d) [m] in the route frame of route_points (B, K, 2):
    the inverse of `to_ego`.

    It starts from the foot of each point on the nearest segment (the first and the last extended
    beyond their ends), exact on the path and away from the vertices, and then takes Gauss-Newton
    steps on `to_ego` itself (in its tangent and normal at s), which remove the difference near a
    vertex, where `to_ego` turns the offset's direction. The anchors' K-means and the intent labels
    read futures through it."""
    _check(points, route_points, "from_ego")
    path = _path(route_points)
    vertices, tangents, lengths, starts, _ = path
    flat = points.reshape(points.shape[0], -1, 2)
    relative = flat[:, :, None] - vertices[:, None, :-1]  # (B, N, K, 2)
    along = (relative * tangents[:, None]).sum(-1)  # (B, N, K)
    segments = lengths.shape[1]
    low = torch.zeros_like(lengths)
    low[:, 0] = -float("inf")
    high = lengths.clone()
    high[:, segments - 1] = float("inf")
    along = torch.maximum(torch.minimum(along, high[:, None]), low[:, None])
    feet = vertices[:, None, :-1] + along[..., None] * tangents[:, None]
    nearest = (flat[:, :, None] - feet).norm(dim=-1).argmin(-1)  # (B, N)
    along = along.gather(2, nearest[..., None])[..., 0]
    tangent = _gather(tangents, nearest)
    offset = flat - (_gather(vertices[:, :-1], nearest) + along[..., None] * tangent)
    d = tangent[..., 0] * offset[..., 1] - tangent[..., 1] * offset[..., 0]
    sd = torch.stack([_gather(starts, nearest) + along, d], dim=-1)
    for _ in range(refinements):
        mapped, tangent = _mapped(sd, path)
        miss = flat - mapped
        sd = sd + torch.stack([(miss * tangent).sum(-1), tangent[..., 0] * miss[..., 1] - tangent[..., 1] * miss[..., 0]],
                              dim=-1)
    return sd.reshape(points.shape)
