"""The navigation command a route gives the planner: right, left or straight, from where the route
goes within the planning horizon (VAD's rule)."""
from __future__ import annotations

from enum import IntEnum

import numpy as np


class Command(IntEnum):
    """Driving command, in VAD's order."""

    RIGHT = 0
    LEFT = 1
    STRAIGHT = 2


COMMAND_NAMES = tuple(c.name.lower() for c in Command)
COMMAND_LATERAL_THRESHOLD_M = 2.0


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
