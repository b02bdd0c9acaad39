"""The navigation command a route gives the planner: right, left or straight, from where the route
goes within the planning horizon (VAD's +-2 m rule); and the route points, its lane centre at fixed
distances ahead, which a network may read beside it (route_points).

One source for the data and the closed loop: `route_command` reads the route's lane centre
COMMAND_HORIZON_S ahead on highway-env's road, the same call when the data engine records the expert
and when the simulator hands a planner its observation. nuScenes-style datasets (VAD, UniAD) apply
the rule to the recorded future instead; that command tells the network where the expert went (a
lane change reads as left or right), which no route can tell it in closed loop, where a network
trained on it, handed "straight" in the middle of a lane change, went on straight off the road.
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np

from cogad.sim.frames import from_highway_env, world_to_ego


class Command(IntEnum):
    """Driving command, in VAD's order."""

    RIGHT = 0
    LEFT = 1
    STRAIGHT = 2


COMMAND_NAMES = tuple(c.name.lower() for c in Command)
COMMAND_LATERAL_THRESHOLD_M = 2.0
COMMAND_HORIZON_S = 3.0  # [s] where the route is looked at: the planning horizon
# the least distance the route is looked ahead: a car that slows before a junction would otherwise
# look no further than the junction's entry, read "straight" there, and a network told "straight"
# where its lane turns planned to stand still (5 m had held a car waiting to turn left for 9 s)
COMMAND_MIN_LOOKAHEAD_M = 15.0
# [m] along the route's lane centre: the route points a network may read beside the command (the
# target points of TransFuser and TCP). Fixed distances, not a time ahead: a point at the speed times
# a horizon would tell a network of the paper's setting, which reads no ego state, its speed.
ROUTE_POINT_DISTANCES_M = (10.0, 20.0, 40.0, 60.0)


def driving_command(future_xy: np.ndarray, mask: np.ndarray) -> Command:
    """The usual rule: lateral offset of the last valid future waypoint >= +2 m left, <= -2 m right.

    future_xy: (T, 2) [m] ego frame; mask: (T,) bool. No valid waypoint -> STRAIGHT.
    """
    valid = np.flatnonzero(mask)
    if len(valid) == 0:
        return Command.STRAIGHT
    lateral = float(future_xy[valid[-1], 1])
    if lateral >= COMMAND_LATERAL_THRESHOLD_M:
        return Command.LEFT
    if lateral <= -COMMAND_LATERAL_THRESHOLD_M:
        return Command.RIGHT
    return Command.STRAIGHT


def route_lanes_from(route: list, lane_index) -> list:
    """The route's lanes from the one on `lane_index`'s road on (highway-env's next_lane expects the
    route to start at the current road; a route already passed would only make it log complaints)."""
    for k, lane in enumerate(route):
        if tuple(lane[:2]) == tuple(lane_index[:2]):
            return list(route[k:])
    return []


def route_point(vehicle, route: list, distance: float) -> np.ndarray:
    """The point of the route's lane centre `distance` [m] ahead of a highway-env vehicle, along its
    lane and the route's next lanes (highway-env's frame)."""
    network = vehicle.road.network
    index = vehicle.lane_index
    lane = network.get_lane(index)
    s, _ = lane.local_coordinates(vehicle.position)
    remaining = distance
    for _ in range(20):
        if s + remaining <= lane.length:
            return np.asarray(lane.position(s + remaining, 0.0), float)
        remaining -= max(lane.length - s, 0.0)
        try:
            index = network.next_lane(index, route=route_lanes_from(route, index), position=vehicle.position)
        except (KeyError, IndexError, ValueError):
            break
        lane, s = network.get_lane(index), 0.0
    return np.asarray(lane.position(lane.length, 0.0), float)


def route_points(vehicle, route: list) -> np.ndarray:
    """(len(ROUTE_POINT_DISTANCES_M), 2) [m] the route's lane centre at each of those distances ahead
    of a highway-env vehicle, in the project's world frame (cogad.sim.frames): one source for what
    the data engine records and what the closed loop hands a planner."""
    return from_highway_env(np.array([route_point(vehicle, route, d) for d in ROUTE_POINT_DISTANCES_M]))


def route_command(vehicle, route: list) -> Command:
    """Right/left/straight for a highway-env vehicle on a route (a list of lane indices; empty: the
    road's own next lanes): where the route's lane centre lies COMMAND_HORIZON_S ahead (and at least
    COMMAND_MIN_LOOKAHEAD_M), seen from the vehicle's lane at its position (not from its heading,
    which in a lane change would read as a turn)."""
    target = route_point(vehicle, route, max(float(vehicle.speed) * COMMAND_HORIZON_S, COMMAND_MIN_LOOKAHEAD_M))
    lane = vehicle.road.network.get_lane(vehicle.lane_index)
    s, _ = lane.local_coordinates(vehicle.position)
    origin, heading = from_highway_env(np.asarray(lane.position(s, 0.0), float), float(lane.heading_at(s)))
    local = world_to_ego(from_highway_env(target[None]), origin, heading)[0]
    return driving_command(local[None], np.array([True]))
