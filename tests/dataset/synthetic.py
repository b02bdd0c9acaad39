"""Small hand-built episodes and maps, so that data tests need no simulator where none is needed."""
from __future__ import annotations

import numpy as np

from cogad.sim.commands import ROUTE_POINT_DISTANCES_M, Command
from cogad.sim.recorder import EpisodeLog
from cogad.sim.road_map import DASH_LENGTH_M, DASH_PERIOD_M, MapClass, RoadMap


def straight_road(length: float = 400.0, lanes: int = 2, width: float = 4.0) -> RoadMap:
    """Lanes along +x from x=-50, lane i centred at y = -i*width; dashed dividers between lanes."""
    x = np.arange(-50.0, length + 1e-9, 1.0)
    lines, classes, quads = [], [], []
    for i in range(lanes):
        yc = -i * width
        left = np.stack([x, np.full_like(x, yc + width / 2)], 1)
        right = np.stack([x, np.full_like(x, yc - width / 2)], 1)
        lines.append(np.stack([x, np.full_like(x, yc)], 1))
        classes.append(MapClass.CENTRELINE)
        quads.append(np.stack([left[:-1], left[1:], right[1:], right[:-1]], 1))
    lines.append(np.stack([x, np.full_like(x, width / 2)], 1))
    classes.append(MapClass.BOUNDARY)
    lines.append(np.stack([x, np.full_like(x, -(lanes - 0.5) * width)], 1))
    classes.append(MapClass.BOUNDARY)
    dashes = []
    for i in range(1, lanes):
        y = width / 2 - i * width
        lines.append(np.stack([x, np.full_like(x, y)], 1))
        classes.append(MapClass.DIVIDER)
        for start in np.arange(-48.0, length - DASH_LENGTH_M, DASH_PERIOD_M):
            dashes.append([[start, y], [start + DASH_LENGTH_M, y]])
    return RoadMap(tuple(lines), np.array(classes, np.int8), np.concatenate(quads), np.array(dashes, float))


def constant_velocity_log(speed: float = 10.0, seconds: float = 8.0, agent_offset=(15.0, -4.0), agent_speed: float = 12.0) -> EpisodeLog:
    """Ego along +x at constant speed; one agent in the next lane at its own constant speed."""
    t = np.arange(0.0, seconds + 1e-9, 0.1)
    states = np.zeros((len(t), 2, 6))
    states[:, 0, 0] = speed * t
    states[:, 0, 3] = speed
    states[:, 1, 0] = agent_offset[0] + agent_speed * t
    states[:, 1, 1] = agent_offset[1]
    states[:, 1, 3] = agent_speed
    states[:, :, 4] = 5.0
    states[:, :, 5] = 2.0
    present = np.ones((len(t), 2), bool)
    commands = np.full(len(t), Command.STRAIGHT, np.int8)  # one straight road, no turn on its route
    # the route goes on along the ego's lane: its points lie ahead of the ego along +x
    route_points = np.zeros((len(t), len(ROUTE_POINT_DISTANCES_M), 2))
    route_points[..., 0] = states[:, 0, 0, None] + np.asarray(ROUTE_POINT_DISTANCES_M)
    return EpisodeLog("highway", 7, 1.0, states, present, np.zeros(2, np.int8), straight_road(), "ok", commands=commands,
                      route_points=route_points)
