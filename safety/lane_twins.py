"""Step 1b: lane twins. Each of the likeliest candidates is also tried along the route lane: the same
distance travelled by each waypoint (the planner's own speed profile: when to go, slow down or
stop), on the lane's centre line instead of the planner's own path. The following twin is the
likeliest candidate once more along the lane, at the speed that follows the lane's leader by the
intelligent driver model (following_twin).

Why: a learned planner's speed is usually better than its path where its training data are thin.
The shipped network, told "right" at a junction, plans a right turn that cuts the corner by 2 m or
more; the hand-off then leaves the road, or every candidate is refused and the car stops at the
junction for good (highway-env intersection, held-out seeds: no candidate within 2 m of the lane
0.4 s before the road exit). The twin keeps the network's decision of how far to go and takes the
path from the map, the path-speed split of classical planners. Twins go through every later step
as any candidate does (screening, road, score, refinement, verification); the hand-off names the
candidate a selected twin came from.

The twin starts where the ego stands and along its heading: its sideways offset from the lane's
centre line runs from the ego's, at the slope of the ego's heading against the lane, to none over the
distance the candidate covers in LANE_JOIN_S, at least LANE_JOIN_MIN_M (a cubic, flat where it
joins), so that a car beside the centre is not asked to jump onto it, at speed or from a
standstill. A join that closed the offset along a straight line, whatever the car's heading, asked
a car heading out of a bend for a kink it could not drive: smoothing rounded it off outward, every
tick again, and on highway-env's roundabout exits the car drifted to its lane's edge and off the road.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from cogad.safety.geometry import arc_length
from cogad.safety.scoring import RouteLine
from cogad.safety.screening import screened_modes
from cogad.safety.types import BoxColumn, Candidates, EgoState, PredictedAgents, VehicleParams
from cogad.safety.validate import ValidatedInputs

# the sideways offset from the centre line closes over the distance the candidate travels in
# LANE_JOIN_S, and over at least LANE_JOIN_MIN_M: a twin that joined within its first second asked a
# car starting from a standstill 1 m beside the centre for a sideways step no steering can make
# (every refinement failed, and the car stood there for the rest of the episode)
LANE_JOIN_S = 1.0  # [s]
LANE_JOIN_MIN_M = 8.0  # [m]
# the steepest the join may start against the lane (sideways metres per metre along it, 45 degrees):
# a car across its lane joins it as if at this angle
MAX_JOIN_SLOPE = 1.0
# a twin counts this share of its source's probability: the planner's own path stays the choice
# unless it fails a gate or strays from the lane (the most likely candidate: by more than 1.6 m
# under the default weights, where route adherence outweighs the halved probability); at equal
# probability the twin, on the centre line by construction, won 79 % of the ticks, the highway's
# straight lanes included
TWIN_PROBABILITY_SHARE = 0.5
TWIN_OF = "lane_twin_of:"  # the reason a hand-off built from a twin carries, with its source's index
FOLLOWING_TWIN = "following_twin"  # and the one built from the following twin carries this too

# The following twin's speed: the intelligent driver model (Treiber, Hennecke and Helbing 2000), with
# which highway-env's own cars follow their leaders, at highway-env's time gap and exponent; the
# standstill gap is bumper to bumper
IDM_TIME_GAP_S = 1.5
IDM_STANDSTILL_GAP_M = 3.0
IDM_COMFORT_BRAKE = 3.0  # [m/s^2]
IDM_EXPONENT = 4
IDM_DT = 0.1  # [s] the model's step
# an agent mode is in the lane while its centre is within this of the centre line, beyond the two
# half widths: it then overlaps the ego's swath along the lane
IN_LANE_MARGIN_M = 0.5


def lane_twins(candidates: Candidates, lane: np.ndarray | None, count: int) -> tuple[Candidates, np.ndarray] | None:
    """The twins of the `count` likeliest candidates (ties: the lower index) along the route lane's
    centre line (K, 2), at TWIN_PROBABILITY_SHARE of their probabilities, and the index in
    `candidates` each came from; None when there is no usable lane, no candidate or count is 0.
    The candidates must be finite (validated)."""
    line = RouteLine.of(lane)
    n = candidates.count
    if line is None or n == 0 or count <= 0:
        return None
    source = _likeliest(candidates)[:count]
    way = np.asarray(candidates.waypoints, float)[source]  # (k, T, 2)
    # (k, T): the distance each waypoint lies along the candidate, from the ego
    travelled = arc_length(np.concatenate([np.zeros((len(source), 1, 2)), way], 1))[:, 1:]
    return _twin_candidates(candidates, source, _along_lane(line, travelled, candidates.dt))


def _likeliest(candidates: Candidates) -> np.ndarray:
    """The candidates' indices, likeliest first (ties: the lower index)."""
    return np.lexsort((np.arange(candidates.count), -np.asarray(candidates.probabilities, float)))


def _twin_candidates(candidates: Candidates, source: np.ndarray, waypoints: np.ndarray) -> tuple[Candidates, np.ndarray]:
    """Twins (k, T, 2) of the candidates `source`, at TWIN_PROBABILITY_SHARE of their probabilities."""
    return (Candidates(waypoints, TWIN_PROBABILITY_SHARE * np.asarray(candidates.probabilities, float)[source],
                       np.asarray(candidates.intent_ids)[source], np.asarray(candidates.mode_ids)[source],
                       candidates.dt), source)


def _along_lane(line: RouteLine, travelled: np.ndarray, dt: float) -> np.ndarray:
    """Waypoints (k, T, 2) that lie travelled (k, T) [m] along the lane from the ego at dt, 2 dt, ...
    [s], joining the centre line from the ego's offset and heading (the module's docstring)."""
    origin = np.zeros((1, 2))
    start, offset = line.nearest(origin)
    points, tangent = line.at(start[0] + travelled.reshape(-1))
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
    here, here_tangent = line.at(start)
    side = np.sign(here_tangent[0, 0] * (0.0 - here[0, 1]) - here_tangent[0, 1] * (0.0 - here[0, 0]))
    t = np.arange(1, travelled.shape[1] + 1) * dt
    # (k, 1): how far each twin travels while it joins the centre line
    join_m = np.maximum(LANE_JOIN_MIN_M, [np.interp(LANE_JOIN_S, t, row) for row in travelled])[:, None]
    # the sideways offset along the way (k, T), a cubic in the share u of the join: from the ego's
    # offset and the slope its heading has against the lane's (sideways metres per metre along it)
    # to 0 and flat at the join's end
    u = np.minimum(travelled / join_m, 1.0)
    slope = -here_tangent[0, 1] / max(here_tangent[0, 0], 1e-3)
    slope = float(np.clip(slope, -MAX_JOIN_SLOPE, MAX_JOIN_SLOPE))
    sideways = side * offset[0] * (1 - 3 * u ** 2 + 2 * u ** 3) + slope * join_m * (u - 2 * u ** 2 + u ** 3)
    return (points + normal * sideways.reshape(-1)[:, None]).reshape(travelled.shape + (2,))


def following_twin(candidates: Candidates, lane: np.ndarray | None, agents: PredictedAgents, ego: EgoState,
                   vehicle: VehicleParams, min_confidence: float, min_mode_prob: float
                   ) -> tuple[Candidates, np.ndarray] | None:
    """The likeliest candidate's twin along the route lane, at the speed with which the intelligent
    driver model follows the lane's leader (PDM-Closed's proposals: a centre line at IDM speeds),
    towards the candidate's own end speed; and its source (an array of one index). None as for
    lane_twins.

    The leader at each instant is the nearest agent mode ahead whose centre is in the lane (the
    screening's thresholds: each confident agent's likeliest mode, and every mode at least
    min_mode_prob likely), at its forecast position along the lane; a mode that enters the lane later
    (a car crossing it) leads from now, standing where it will enter, until it has left it, so that
    the twin slows in time, waits for it and goes on once it has passed. Why: where the
    network's candidates all run into a slower leader, or into a crossing car, the layer had only its
    stops, ticks too late (a held-out exit episode closed on a braking leader at 19 m/s behind a lane
    change that became blocked)."""
    line = RouteLine.of(lane)
    n, steps = candidates.count, candidates.waypoints.shape[1] if candidates.count else 0
    if line is None or n == 0 or steps < 2:
        return None
    source = int(_likeliest(candidates)[0])
    way = np.asarray(candidates.waypoints, float)[source]
    desired = max(float(np.linalg.norm(way[-1] - way[-2])) / candidates.dt, 0.5)
    horizon = steps * candidates.dt
    t = np.arange(int(round(horizon / IDM_DT)) + 1) * IDM_DT
    ego_s = float(line.nearest(np.zeros((1, 2)))[0][0])
    lead_s, lead_v = _leaders(line, agents, t, vehicle.width, min_confidence, min_mode_prob)  # (M, len(t))
    a_max = vehicle.max_accel
    v, x = max(float(ego.speed), 0.0), 0.0
    travelled = [0.0]
    for k in range(len(t) - 1):
        front = ego_s + x + 0.5 * vehicle.length
        gaps = lead_s[:, k] - front
        ahead = np.flatnonzero(np.isfinite(gaps) & (lead_s[:, k] > ego_s + x))
        accel = a_max * (1.0 - (v / desired) ** IDM_EXPONENT)
        if len(ahead):
            j = ahead[np.argmin(gaps[ahead])]
            wanted = IDM_STANDSTILL_GAP_M + max(0.0, v * IDM_TIME_GAP_S
                                                + v * (v - lead_v[j, k]) / (2.0 * np.sqrt(a_max * IDM_COMFORT_BRAKE)))
            accel -= a_max * (wanted / max(float(gaps[j]), 0.1)) ** 2
        accel = min(max(accel, -vehicle.max_brake), a_max)
        v_next = max(v + accel * IDM_DT, 0.0)
        x += 0.5 * (v + v_next) * IDM_DT
        v = v_next
        travelled.append(x)
    at = np.interp(np.arange(1, steps + 1) * candidates.dt, t, np.asarray(travelled))
    return _twin_candidates(candidates, np.array([source]), _along_lane(line, at[None], candidates.dt))


def _leaders(line: RouteLine, agents: PredictedAgents, t: np.ndarray, ego_width: float, min_confidence: float,
             min_mode_prob: float) -> tuple[np.ndarray, np.ndarray]:
    """(rear (M, len(t)), speed (M, len(t))): where along the lane each screened agent mode's rear
    end is at times t [s] (NaN while its centre is not in the lane) and how fast it moves along it."""
    if agents.count == 0:
        return np.zeros((0, len(t))), np.zeros((0, len(t)))
    ai, mi = screened_modes(agents, min_confidence, min_mode_prob)
    now = agents.boxes[ai, None, :BoxColumn.LENGTH]
    path = np.concatenate([now, agents.futures[ai, mi]], axis=1)  # (M, K+1, 3): x, y, yaw
    knots = np.arange(path.shape[1])  # in steps of agents.dt
    along, off = (v.reshape(path.shape[:2]) for v in line.nearest(path[..., :2].reshape(-1, 2)))
    _, tangent = line.at(along.reshape(-1))
    tangent = tangent.reshape(path.shape[:2] + (2,))
    # the agent's half extent along the lane, from its heading against the lane's
    cos_rel = np.abs(np.cos(path[..., 2]) * tangent[..., 0] + np.sin(path[..., 2]) * tangent[..., 1])
    half_length, half_width = 0.5 * agents.boxes[ai, BoxColumn.LENGTH, None], 0.5 * agents.boxes[ai, BoxColumn.WIDTH, None]
    extent = half_length * cos_rel + half_width * np.sqrt(np.maximum(1.0 - cos_rel ** 2, 0.0))
    inside = off <= 0.5 * ego_width + half_width + IN_LANE_MARGIN_M
    rear = along - extent
    rate = np.diff(along, axis=1) / agents.dt
    speed = np.c_[rate, rate[:, -1:]] if path.shape[1] > 1 else np.zeros_like(rear)  # forward differences
    # a mode that enters the lane later (a car crossing it, or cutting in) stands where it enters from
    # now on: the twin then slows in time to let it through, rather than braking once it is there
    entering = inside.any(axis=1) & ~inside[:, 0]
    first = inside.argmax(axis=1)
    before = entering[:, None] & (np.arange(inside.shape[1])[None] < first[:, None])
    rear = np.where(before, rear[np.arange(len(ai)), first][:, None], rear)
    speed = np.where(before, 0.0, speed)
    inside = inside | before
    # linear in time between the forecast's steps, held past its last (all rows at once)
    at = np.clip(t / agents.dt, 0.0, len(knots) - 1)
    low = np.minimum(at.astype(int), max(len(knots) - 2, 0))
    high = np.minimum(low + 1, len(knots) - 1)
    w = (at - low)[None]

    def between(values: np.ndarray) -> np.ndarray:
        return values[:, low] * (1.0 - w) + values[:, high] * w

    in_lane = between(inside.astype(float)) > 0.5
    return np.where(in_lane, between(rear), np.nan), np.maximum(between(speed), 0.0)


def with_lane_twins(val: ValidatedInputs, lane: np.ndarray | None, count: int,
                    following: tuple[EgoState, VehicleParams, float, float] | None = None) -> ValidatedInputs:
    """The validated inputs with the twins of their likeliest candidates appended (numbered on from
    the caller's candidates, kept and dropped, each source named in twin_of), and the following twin
    last where `following` gives (ego, vehicle, min_confidence, min_mode_prob); unchanged without
    twins."""
    made = [lane_twins(val.candidates, lane, count),
            following_twin(val.candidates, lane, val.agents, *following) if following is not None else None]
    parts = [val.candidates] + [twins for twins, _ in filter(None, made)]
    if len(parts) == 1:
        return val
    source = np.concatenate([index for _, index in filter(None, made)])
    numbers = len(val.candidate_index) + len(val.dropped_candidates) + np.arange(len(source))
    joined = Candidates(np.concatenate([np.asarray(c.waypoints, float) for c in parts]),
                        np.concatenate([np.asarray(c.probabilities, float) for c in parts]),
                        np.concatenate([np.asarray(c.intent_ids) for c in parts]),
                        np.concatenate([np.asarray(c.mode_ids) for c in parts]), val.candidates.dt)
    sources = val.candidate_index[source].tolist()
    return replace(val, candidates=joined, candidate_index=np.r_[val.candidate_index, numbers],
                   twin_of=dict(zip(numbers.tolist(), sources)),
                   following_twin=int(numbers[-1]) if made[1] is not None else -1)
