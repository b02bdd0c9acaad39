"""Step 1b: lane twins. Each of the likeliest candidates is also tried along the route lane: the same
distance travelled by each waypoint (the planner's own speed profile: when to go, slow down or
stop), on the lane's centre line instead of the planner's own path.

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
from cogad.safety.types import Candidates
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


def lane_twins(candidates: Candidates, lane: np.ndarray | None, count: int) -> tuple[Candidates, np.ndarray] | None:
    """The twins of the `count` likeliest candidates (ties: the lower index) along the route lane's
    centre line (K, 2), at TWIN_PROBABILITY_SHARE of their probabilities, and the index in
    `candidates` each came from; None when there is no usable lane, no candidate or count is 0.
    The candidates must be finite (validated)."""
    line = RouteLine.of(lane)
    n = candidates.count
    if line is None or n == 0 or count <= 0:
        return None
    source = np.lexsort((np.arange(n), -np.asarray(candidates.probabilities, float)))[:count]
    way = np.asarray(candidates.waypoints, float)[source]  # (k, T, 2)
    # (k, T): the distance each waypoint lies along the candidate, from the ego
    travelled = arc_length(np.concatenate([np.zeros((len(source), 1, 2)), way], 1))[:, 1:]
    origin = np.zeros((1, 2))
    start, offset = line.nearest(origin)
    points, tangent = line.at(start[0] + travelled.reshape(-1))
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
    here, here_tangent = line.at(start)
    side = np.sign(here_tangent[0, 0] * (0.0 - here[0, 1]) - here_tangent[0, 1] * (0.0 - here[0, 0]))
    t = np.arange(1, way.shape[1] + 1) * candidates.dt
    # (k, 1): how far each twin travels while it joins the centre line
    join_m = np.maximum(LANE_JOIN_MIN_M, [np.interp(LANE_JOIN_S, t, row) for row in travelled])[:, None]
    # the sideways offset along the way (k, T), a cubic in the share u of the join: from the ego's
    # offset and the slope its heading has against the lane's (sideways metres per metre along it)
    # to 0 and flat at the join's end
    u = np.minimum(travelled / join_m, 1.0)
    slope = -here_tangent[0, 1] / max(here_tangent[0, 0], 1e-3)
    slope = float(np.clip(slope, -MAX_JOIN_SLOPE, MAX_JOIN_SLOPE))
    sideways = side * offset[0] * (1 - 3 * u ** 2 + 2 * u ** 3) + slope * join_m * (u - 2 * u ** 2 + u ** 3)
    twins = (points + normal * sideways.reshape(-1)[:, None]).reshape(way.shape)
    return (Candidates(twins, TWIN_PROBABILITY_SHARE * np.asarray(candidates.probabilities, float)[source],
                       np.asarray(candidates.intent_ids)[source], np.asarray(candidates.mode_ids)[source],
                       candidates.dt), source)


def with_lane_twins(val: ValidatedInputs, lane: np.ndarray | None, count: int) -> ValidatedInputs:
    """The validated inputs with the twins of their likeliest candidates appended (numbered on from
    the caller's candidates, kept and dropped, each source named in twin_of); unchanged without
    twins."""
    made = lane_twins(val.candidates, lane, count)
    if made is None:
        return val
    twins, source = made
    c = val.candidates
    numbers = len(val.candidate_index) + len(val.dropped_candidates) + np.arange(twins.count)
    joined = Candidates(np.concatenate([np.asarray(c.waypoints, float), twins.waypoints]),
                        np.r_[np.asarray(c.probabilities, float), twins.probabilities],
                        np.r_[np.asarray(c.intent_ids), twins.intent_ids], np.r_[np.asarray(c.mode_ids), twins.mode_ids],
                        c.dt)
    sources = val.candidate_index[source].tolist()
    return replace(val, candidates=joined, candidate_index=np.r_[val.candidate_index, numbers],
                   twin_of=dict(zip(numbers.tolist(), sources)))
