"""The cars that would drive into the ego where it stands, forecast to stop short of it where they can.

A forecast that drives a car at its own speed along its path (the sensor's constant-velocity and
lane forecasts, the network's modes) runs it into an ego that waits in that path. Measured at
junctions: the car behind, 12 m back at 6 m/s, was forecast through the waiting ego at 1.3 s; a
crossing car was forecast through the side of an ego that had stopped in the junction. Every
candidate that waited or crept collided with them, every one that went collided with the other
traffic, and the ego stood for the rest of the episode. Road traffic does not drive into a car in
its path (the simulator's cars follow whatever is on their lane ahead by IDM, and RSS's proper
response has every car brake at no less than a reasonable rate), so a car whose forecast reaches
the ego's box where it stands now, front first, and that can stop YIELD_GAP_M (along its path)
short of it braking at no more than YIELD_BRAKE, is forecast to stop there at the latest. A car
that passes the ego, however near, keeps its forecast.

This keeps a hand-off as safe as it was against everything such a car can do while it brakes that
hard: the layer's plans never move backwards, and the forecast changes only from where the car
would reach the box the ego stands in now. A car too close or too fast to stop in time keeps its
forecast, and the layer plans around it as before (an emergency stop that it would still hit is
flagged as ever).
"""
from __future__ import annotations

import numpy as np

from cogad.safety.geometry import along_paths, box_separation
from cogad.safety.types import BoxColumn, PredictedAgents

YIELD_BRAKE = 5.0  # [m/s^2] a firm stop (highway-env's IDM brakes at up to 5 m/s^2 in comfort)
YIELD_GAP_M = 1.0  # [m] how far short of the ego's box a car stops at the latest
ARC_STEP_M = 0.25  # [m] how finely a forecast path is searched for where it reaches the ego


def yielding_agents(agents: PredictedAgents, ego_length: float, ego_width: float,
                    brake: float = YIELD_BRAKE, gap_m: float = YIELD_GAP_M) -> PredictedAgents:
    """The agents, each forecast mode that runs the agent's box into the ego's box (ego_length x
    ego_width, centred on the ego frame's origin and heading +x: where the ego is now) front first
    (the ego ahead of the agent's centre where they first touch) held gap_m along its path short of
    that, where the agent can stop there braking at `brake` [m/s^2] from the fastest it drives
    before it gets there. An agent that touches the ego already keeps its forecast.

    Each mode's path is searched every ARC_STEP_M only over the forecast steps whose swept box (the
    box's half diagonal around the step's two ends) meets the ego's box, from the first of them on:
    most paths meet it nowhere, and the rest in a step or three."""
    if agents.count == 0:
        return agents
    boxes, futures = agents.boxes, np.asarray(agents.futures, float)
    a, k, steps = futures.shape[:3]
    ego = (ego_length, ego_width)
    reach = np.array(ego) / 2
    clear_now = box_separation(np.zeros(2), 0.0, *ego, boxes[:, :2], boxes[:, BoxColumn.YAW],
                               boxes[:, BoxColumn.LENGTH], boxes[:, BoxColumn.WIDTH]) > 0
    # every (agent, mode) as a row: its path from the box now, its steps' lengths and arc
    path = np.concatenate([np.broadcast_to(boxes[:, None, None, :3], (a, k, 1, 3)), futures], axis=2).reshape(a * k, steps + 1, 3)
    agent = np.repeat(np.arange(a), k)
    step = np.linalg.norm(np.diff(path[..., :2], axis=1), axis=-1)  # (R, T)
    half_diagonal = 0.5 * np.hypot(boxes[agent, BoxColumn.LENGTH], boxes[agent, BoxColumn.WIDTH])[:, None, None]
    lo = np.minimum(path[:, :-1, :2], path[:, 1:, :2]) - half_diagonal
    hi = np.maximum(path[:, :-1, :2], path[:, 1:, :2]) + half_diagonal
    meets = ((lo <= reach) & (hi >= -reach)).all(-1)  # (R, T): the steps that may touch the ego's box
    rows = np.flatnonzero(meets.any(1) & clear_now[agent] & (step.sum(1) > ARC_STEP_M))
    if len(rows) == 0:
        return agents
    arc = np.concatenate([np.zeros((len(rows), 1)), np.cumsum(step[rows], axis=1)], axis=1)
    first_step = meets[rows].argmax(1)
    last_step = steps - 1 - meets[rows, ::-1].argmax(1)
    s_from, s_to = arc[np.arange(len(rows)), first_step], arc[np.arange(len(rows)), last_step + 1]
    samples = int(np.ceil((s_to - s_from).max() / ARC_STEP_M)) + 1
    s = np.minimum(s_from[:, None] + np.arange(samples)[None] * ARC_STEP_M, s_to[:, None])  # (R', Q)
    yaw = np.unwrap(path[rows, :, 2], axis=1)
    xy, heading, _, _ = along_paths(s, arc, path[rows, :, :2], yaw)
    touching = box_separation(np.zeros(2), 0.0, *ego, xy, heading, boxes[agent[rows], BoxColumn.LENGTH, None],
                              boxes[agent[rows], BoxColumn.WIDTH, None]) <= 0  # (R', Q)
    first = touching.argmax(1)
    r = np.arange(len(rows))
    # front first: the ego lies ahead of the agent's centre where they first touch
    ahead = -(xy[r, first, 0] * np.cos(heading[r, first]) + xy[r, first, 1] * np.sin(heading[r, first])) > 0
    room = np.where(first > 0, s[r, np.maximum(first - 1, 0)], s_from - ARC_STEP_M) - gap_m  # clear of the ego, less the gap
    # the fastest it drives before it would get there: the speed it must brake from
    fastest = np.where(arc[:, :-1] < room[:, None], step[rows] / agents.dt, 0.0).max(1)
    held = np.flatnonzero(touching.any(1) & ahead & (room > 0) & (fastest ** 2 <= 2.0 * brake * np.maximum(room, 0.0)))
    if len(held) == 0:
        return agents
    out = futures.reshape(a * k, steps, 3).copy()
    held_xy, held_yaw, _, _ = along_paths(np.minimum(arc[held, 1:], room[held, None]), arc[held],
                                          path[rows[held], :, :2], yaw[held])
    out[rows[held], :, :2], out[rows[held], :, 2] = held_xy, held_yaw
    return PredictedAgents(boxes, agents.confidence, agents.classes, out.reshape(futures.shape), agents.mode_probs,
                           agents.dt)
