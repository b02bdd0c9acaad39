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

The same hold keeps the right of way at a junction (`right_of_way_agents`): a car on a lane of lower
priority than the ego's, whose forecast would enter the ego's route ahead, is forecast to stop
short of that route where it can. Measured in highway-env's junctions: a car turning left from the
opposite approach (priority 0, the ego's lane 1) stopped 7 m ahead of the ego to give way, as the
simulator's rules have it do; its forecasts, which drive it on, crossed every candidate that went,
and the ego, which had the right of way, stood beside it for the rest of the episode. A car with the
same or a higher priority keeps its forecast, and so does one that can no longer stop in time or
drives in the route already; one that waits there, at walking pace at most, is forecast to stand.

Off junctions, a lane change keeps MOBIL's safety criterion (`courteous_lane_changes`): a car in
another lane ahead of the ego changes into the ego's lane only where the ego, following it by IDM,
would not have to brake harder than MOBIL_SAFE_BRAKING to keep its gap. A forecast mode that changes
lanes in front of the ego closer than that keeps the car's offset from the route instead. Only a
lane change is held: a car on a lane that runs into the ego's (a roundabout's entry into its ring)
follows its lane, and MOBIL does not judge it; nor can a car on none of the map's lanes. Measured
in merges: a ramp car 16 m ahead, 4 m slower, with the network's modes drifting it halfway into the
ego's lane by 5 s, held the ego back tick after tick; the simulator's cars, like every MOBIL driver,
do not change lanes so (Kesting, Treiber and Helbing 2007), and it stayed on its ramp. The hold is
not a promise: highway-env's MOBIL looks for the new follower on the lane it changes into alone, so
an ego still on the road segment before that lane is not seen, and a ramp car did change lanes 12 m
ahead of it. A car is held only while its centre is OTHER_LANE_M or more off the route; once it
leans into the lane line its forecasts stand again, every mode screened, and the layer brakes for it
as for any cut-in (over 60 merge, highway and exit episodes: merges 87.9 -> 98.5, no collision).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from cogad.safety.geometry import along_paths, along_polyline, arc_length, box_separation, wrap_angle
from cogad.safety.scoring import RouteLine
from cogad.safety.types import BoxColumn, PredictedAgents
from cogad.stack.lane_following import LaneGraph

YIELD_BRAKE = 5.0  # [m/s^2] a firm stop (highway-env's IDM brakes at up to 5 m/s^2 in comfort)
YIELD_GAP_M = 1.0  # [m] how far short of the ego's box a car stops at the latest
# [m] ... and short of the ego's route where it gives way: such a car stops where it is, often within
# a metre of the route (measured in highway-env's junctions: 0.67 m from the ego's box, inflated by
# the screening's margins, along a right turn, from a car turning left into the same exit)
RIGHT_OF_WAY_GAP_M = 0.25
ARC_STEP_M = 0.25  # [m] how finely a forecast path is searched for where it reaches the ego
ROUTE_STEP_M = 1.0  # [m] the ego's box is placed this often along its route, for the right of way
AGENT_MATCH_M, AGENT_MATCH_RAD = 2.0, 0.8  # [m], [rad] how far off a lane's centre and heading a car is still on it
ROUTE_REACH_M = 60.0  # [m] how far along the route the right of way is kept (beyond a 5 s horizon at junction speeds)
# MOBIL's safety criterion, with the IDM of the traffic the ego follows: a lane change is made only
# where the new follower would brake at no more than MOBIL_SAFE_BRAKING behind the car. The IDM
# figures are highway-env's traffic's: the largest acceleration, the comfortable braking, the time
# gap, and the jam distance measured between centres (5 m between bumpers plus a car's length)
MOBIL_SAFE_BRAKING = 2.0  # [m/s^2]
IDM_MAX_ACCEL, IDM_COMFORT_BRAKE, IDM_TIME_GAP_S, IDM_JAM_GAP_M = 3.0, 5.0, 1.5, 10.0
IN_LANE_M = 2.0  # [m] a car whose centre is this near the route's centre line drives in the ego's lane
OTHER_LANE_M = 3.0  # [m] ... and one this far from it in another lane (between the two: changing lanes now)
PARALLEL_RAD = 0.35  # [rad] a car this near the route's heading drives alongside it (beyond: it crosses or joins)


def yielding_agents(agents: PredictedAgents, ego_length: float, ego_width: float,
                    brake: float = YIELD_BRAKE, gap_m: float = YIELD_GAP_M) -> PredictedAgents:
    """The agents, each forecast mode that runs the agent's box into the ego's box (ego_length x
    ego_width, centred on the ego frame's origin and heading +x: where the ego is now) front first
    (the ego ahead of the agent's centre where they first touch) held gap_m along its path short of
    that, where the agent can stop there braking at `brake` [m/s^2] from the fastest it drives
    before it gets there. An agent that touches the ego already keeps its forecast (the car ahead
    of a waiting ego drives off at walking pace as it was forecast to)."""
    return held_short(agents, np.zeros((1, 2)), np.zeros(1), ego_length, ego_width, np.ones(agents.count, bool),
                      brake, gap_m, waiting_stands=False)


def right_of_way_agents(agents: PredictedAgents, lanes: LaneGraph | None, route: np.ndarray, ego_length: float,
                        ego_width: float, reach_m: float = ROUTE_REACH_M, brake: float = YIELD_BRAKE,
                        gap_m: float = RIGHT_OF_WAY_GAP_M) -> PredictedAgents:
    """The agents, each forecast mode that enters the ego's route from a lane of lower priority than
    the route's held short of that route as yielding_agents holds them short of the ego: the ego's
    box placed every ROUTE_STEP_M along `route` (P, 2) [m], ego frame from the ego on, out to
    reach_m. lanes: a LaneGraph with the map's priorities. The route's level is the lowest of the
    lanes it takes within reach_m (each of its points on the lane it fits best); a mode's, that of
    the lane it fits best at its last pose before it comes within reach of the route (within
    AGENT_MATCH_M and AGENT_MATCH_RAD: a car that stops to give way mid-turn sits askew in its lane):
    where a junction's turns branch off, each mode is judged by the turn it takes. A mode on no
    lane, or where the map gives no priorities, keeps its forecast."""
    route = np.asarray(route, float)
    if agents.count == 0 or lanes is None or route.ndim != 2 or len(route) < 2 or not np.isfinite(route).all():
        return agents
    if not lanes.ranked:  # no priorities, or one road: nobody gives way to anybody
        return agents
    length = float(arc_length(route)[-1])
    if length <= 0.0:
        return agents
    s = np.arange(0.0, min(length, reach_m) + 1e-9, ROUTE_STEP_M)
    centres = along_polyline(route, s)
    towards = along_polyline(route, s + 0.5 * ROUTE_STEP_M) - centres
    headings = np.arctan2(towards[:, 1], towards[:, 0])
    # the route's lanes are each metres long: every fourth box's pose finds them all
    on_lane, route_levels = lanes.priorities_at(centres[::4], headings[::4])
    if not on_lane.any():
        return agents
    ego_level = route_levels[on_lane].min()
    boxes, futures = agents.boxes, np.asarray(agents.futures, float)
    # each mode's pose just before it comes within reach of the route: the lane it enters it from
    poses = np.concatenate([np.broadcast_to(boxes[:, None, None, :3], (agents.count, futures.shape[1], 1, 3)),
                            futures[..., :3]], axis=2)  # (A, K, T + 1, 3)
    near_m = 0.5 * (np.hypot(ego_length, ego_width) + np.hypot(boxes[:, BoxColumn.LENGTH], boxes[:, BoxColumn.WIDTH]))
    gap = np.linalg.norm(poses[..., None, :2] - centres[None, None, None], axis=-1).min(-1)  # (A, K, T + 1)
    near = gap <= near_m[:, None, None]
    reaching = near.any(-1)  # (A, K)
    entering = poses[reaching]  # (M, T + 1, 3)
    before = entering[np.arange(len(entering)), np.maximum(near[reaching].argmax(-1) - 1, 0)]  # (M, 3)
    found, level = lanes.priorities_at(before[:, :2], before[:, 2], AGENT_MATCH_M, AGENT_MATCH_RAD)
    gives_way = np.zeros(reaching.shape, bool)
    gives_way[reaching] = found & (level < ego_level)
    return held_short(agents, centres, headings, ego_length, ego_width, gives_way, brake, gap_m)


def held_short(agents: PredictedAgents, centres: np.ndarray, headings: np.ndarray, length: float, width: float,
               eligible: np.ndarray, brake: float = YIELD_BRAKE, gap_m: float = YIELD_GAP_M,
               waiting_stands: bool = True) -> PredictedAgents:
    """The agents, each eligible forecast mode (eligible: (A,) per agent or (A, K) per mode) that
    runs its box front first into any of N boxes length x width at centres (N, 2) [m], headings (N,)
    [rad], held gap_m along its path short of the first of them it would touch, where it can stop
    there braking at `brake` [m/s^2] from the fastest it drives before it gets there. A mode whose
    agent touches one of them already keeps its forecast, unless waiting_stands and it can stop
    within ARC_STEP_M (it waits, at walking pace at most): it is then forecast to stand where it is.

    Each mode's path is searched every ARC_STEP_M only over the forecast steps whose swept box (the
    box's half diagonal around the step's two ends) meets a box's bounds, from the first of them on:
    most paths meet none, and the rest in a step or three."""
    if agents.count == 0 or not np.any(eligible):
        return agents
    boxes, futures = agents.boxes, np.asarray(agents.futures, float)
    a, k, steps = futures.shape[:3]
    centres, headings = np.asarray(centres, float), np.asarray(headings, float)
    c, s_ = np.abs(np.cos(headings)), np.abs(np.sin(headings))
    reach = np.stack([c * length / 2 + s_ * width / 2, s_ * length / 2 + c * width / 2], -1)  # (N, 2) bounds' half sizes
    low, high = centres - reach, centres + reach
    clear_now = (box_separation(centres[None], headings[None], length, width, boxes[:, None, :2],
                                boxes[:, None, BoxColumn.YAW], boxes[:, None, BoxColumn.LENGTH],
                                boxes[:, None, BoxColumn.WIDTH]) > 0).all(1)
    # every (agent, mode) as a row: its path from the box now, its steps' lengths and arc
    path = np.concatenate([np.broadcast_to(boxes[:, None, None, :3], (a, k, 1, 3)), futures], axis=2).reshape(a * k, steps + 1, 3)
    agent = np.repeat(np.arange(a), k)
    step = np.linalg.norm(np.diff(path[..., :2], axis=1), axis=-1)  # (R, T)
    half_diagonal = 0.5 * np.hypot(boxes[agent, BoxColumn.LENGTH], boxes[agent, BoxColumn.WIDTH])[:, None, None]
    lo = np.minimum(path[:, :-1, :2], path[:, 1:, :2]) - half_diagonal
    hi = np.maximum(path[:, :-1, :2], path[:, 1:, :2]) + half_diagonal
    # (R, T): the steps that may touch a box
    meets = ((lo[:, :, None] <= high[None, None]) & (hi[:, :, None] >= low[None, None])).all(-1).any(-1)
    eligible = np.broadcast_to(np.asarray(eligible, bool).reshape(a, -1), (a, k)).reshape(-1)
    out = futures.reshape(a * k, steps, 3).copy()
    # a car in the way already that can stop within a search step (a car that waits, at walking pace
    # at most) is forecast to stand where it is: it waits on
    standing = np.flatnonzero(meets.any(1) & ~clear_now[agent] & eligible & waiting_stands
                              & (step[:, 0] / agents.dt <= np.sqrt(2.0 * brake * ARC_STEP_M)))
    out[standing] = path[standing, :1]
    rows = np.flatnonzero(meets.any(1) & clear_now[agent] & eligible & (step.sum(1) > ARC_STEP_M))
    if len(rows) == 0:
        return agents if len(standing) == 0 else replace(agents, futures=out.reshape(futures.shape))
    arc = np.concatenate([np.zeros((len(rows), 1)), np.cumsum(step[rows], axis=1)], axis=1)
    first_step = meets[rows].argmax(1)
    last_step = steps - 1 - meets[rows, ::-1].argmax(1)
    s_from, s_to = arc[np.arange(len(rows)), first_step], arc[np.arange(len(rows)), last_step + 1]
    samples = int(np.ceil((s_to - s_from).max() / ARC_STEP_M)) + 1
    s = np.minimum(s_from[:, None] + np.arange(samples)[None] * ARC_STEP_M, s_to[:, None])  # (R', Q)
    yaw = np.unwrap(path[rows, :, 2], axis=1)
    xy, heading, _, _ = along_paths(s, arc, path[rows, :, :2], yaw)
    touch = box_separation(centres, headings, length, width, xy[..., None, :], heading[..., None],
                           boxes[agent[rows], BoxColumn.LENGTH, None, None],
                           boxes[agent[rows], BoxColumn.WIDTH, None, None]) <= 0  # (R', Q, N)
    touching = touch.any(-1)
    first = touching.argmax(1)
    r = np.arange(len(rows))
    box = touch[r, first].argmax(-1)  # the first box it would touch there
    # front first: that box lies ahead of the agent's centre where they first touch
    offset = centres[box] - xy[r, first]
    ahead = offset[:, 0] * np.cos(heading[r, first]) + offset[:, 1] * np.sin(heading[r, first]) > 0
    room = np.where(first > 0, s[r, np.maximum(first - 1, 0)], s_from - ARC_STEP_M) - gap_m  # clear of it, less the gap
    # the fastest it drives before it would get there: the speed it must brake from
    # (its speed now counts whatever the room: a car that cannot stop before its first step is not held)
    fastest = np.where(arc[:, :-1] <= room[:, None], step[rows] / agents.dt, 0.0).max(1)
    held = np.flatnonzero(touching.any(1) & ahead & (room >= 0) & (fastest ** 2 <= 2.0 * brake * np.maximum(room, 0.0)))
    if len(held) == 0:
        return agents if len(standing) == 0 else replace(agents, futures=out.reshape(futures.shape))
    held_xy, held_yaw, _, _ = along_paths(np.minimum(arc[held, 1:], room[held, None]), arc[held],
                                          path[rows[held], :, :2], yaw[held])
    out[rows[held], :, :2], out[rows[held], :, 2] = held_xy, held_yaw
    return replace(agents, futures=out.reshape(futures.shape))


def idm_interaction_braking(gap_m: np.ndarray, speed: float, closing: np.ndarray) -> np.ndarray:
    """The IDM's braking term [m/s^2] (positive) of a follower at `speed` [m/s] behind a car gap_m
    [m] ahead (centre to centre) that it closes on at `closing` [m/s]: a_max (s* / s)^2, with the
    desired gap s* = s0 + v T + v dv / (2 sqrt(a_max b)). The follower's whole IDM acceleration is
    at most a_max less this (its free-road term is at most a_max)."""
    desired = IDM_JAM_GAP_M + speed * IDM_TIME_GAP_S + speed * closing / (2.0 * np.sqrt(IDM_MAX_ACCEL * IDM_COMFORT_BRAKE))
    return IDM_MAX_ACCEL * (np.maximum(desired, 0.0) / np.maximum(gap_m, 0.1)) ** 2


def courteous_lane_changes(agents: PredictedAgents, route: np.ndarray | None, ego_speed: float,
                           ego_length: float, lanes: LaneGraph | None) -> PredictedAgents:
    """The agents, each forecast mode that changes into the ego's lane ahead of it held in the
    agent's own lane where MOBIL's safety criterion forbids the change: the agent drives alongside
    the route (heading within PARALLEL_RAD of it), in another lane now (its centre at least
    OTHER_LANE_M from the route's centre line), ahead of the ego, and the ego following it by IDM
    would brake harder than MOBIL_SAFE_BRAKING even at its largest free-road acceleration. Such a
    mode keeps its progress along the route and the agent's offset from the route now. route (P, 2)
    [m]: the ego's lane centre, ego frame. Only a lane change is held: the car must be on one of
    the map's lanes (lanes), and no way along that lane and the lanes that continue it may lead
    into the route (a roundabout's entry runs into the ring, and a car following it does not
    change lanes: MOBIL does not judge it). A car changing lanes already (nearer the route than
    OTHER_LANE_M), one behind the ego, one that crosses or joins the route at an angle, one far
    enough ahead, one on no lane of the map, and every car where no map is given keep their
    forecasts."""
    line = RouteLine.of(route)
    if agents.count == 0 or line is None or lanes is None or lanes.count == 0:
        return agents
    boxes, futures = agents.boxes, np.asarray(agents.futures, float)
    k, steps = futures.shape[1:3]
    ego_s = float(line.nearest(np.zeros((1, 2)))[0][0])
    along, across = _route_frame(line, boxes[:, :2])  # (A,)
    _, tangent = line.at(along)
    route_heading = np.arctan2(tangent[:, 1], tangent[:, 0])
    parallel = np.abs(wrap_angle(boxes[:, BoxColumn.YAW] - route_heading)) <= PARALLEL_RAD
    ahead = along - ego_s > 0.5 * (ego_length + boxes[:, BoxColumn.LENGTH])
    candidates = parallel & ahead & (np.abs(across) >= OTHER_LANE_M)
    if not candidates.any():
        return agents
    out = futures.copy()
    changed = False
    for i in np.flatnonzero(candidates):
        m_along, m_across = _route_frame(line, futures[i, :, :, :2].reshape(-1, 2))
        m_along, m_across = m_along.reshape(k, steps), m_across.reshape(k, steps)
        enters = (np.abs(m_across) < IN_LANE_M).any(1)  # (K,) the modes that change into the ego's lane
        if not enters.any() or not _keeps_beside(lanes, line, boxes[i], float(m_along[enters].max() - along[i]), ego_s):
            continue
        # its speed along the route now, from its likeliest mode's first step
        likeliest = int(np.argmax(agents.mode_probs[i]))
        speed = (m_along[likeliest, 0] - along[i]) / agents.dt
        braking = idm_interaction_braking(np.array(along[i] - ego_s), ego_speed, np.array(ego_speed - speed))
        if float(braking) - IDM_MAX_ACCEL <= MOBIL_SAFE_BRAKING:
            continue  # the change is safe for the ego by MOBIL: the forecast stands
        points, tangents = line.at(m_along[enters].ravel())
        normal = np.stack([-tangents[:, 1], tangents[:, 0]], -1)
        kept = points + normal * across[i]
        out[i, enters, :, :2] = kept.reshape(int(enters.sum()), steps, 2)
        out[i, enters, :, 2] = np.arctan2(tangents[:, 1], tangents[:, 0]).reshape(int(enters.sum()), steps)
        changed = True
    return replace(agents, futures=out) if changed else agents


def _keeps_beside(lanes: LaneGraph, line: RouteLine, box: np.ndarray, reach_m: float, ego_s: float) -> bool:
    """Whether the car (box (5,)) is on one of the map's lanes and every way along its lane and the
    lanes that continue it, reach_m [m] on, stays out of the ego's lane ahead (IN_LANE_M or more
    off the route): then it can reach the ego's lane only by changing lanes."""
    paths = lanes.paths(box[:2], float(box[BoxColumn.YAW]), max(reach_m, 0.0) + IN_LANE_M)
    if not paths:
        return False
    for path in paths:
        along, across = _route_frame(line, path)
        if ((np.abs(across) < IN_LANE_M) & (along > ego_s)).any():
            return False
    return True


def _route_frame(line: RouteLine, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance along the route (P,), signed offset from it (P,), left positive) [m] of points (P, 2)."""
    along, off = line.nearest(points)
    on, tangent = line.at(along)
    side = np.sign(tangent[:, 0] * (points[:, 1] - on[:, 1]) - tangent[:, 1] * (points[:, 0] - on[:, 0]))
    return along, np.where(side == 0, 1.0, side) * off
