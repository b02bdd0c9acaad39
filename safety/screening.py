"""Step 3: collision screening of every candidate against every likely agent mode, continuously in
time, with python-fcl confirming every collision.

Between two samples (0.1 s apart) both boxes move linearly, as the hand-off's interpolation and the
agents' forecasts do, so a small or fast object may cross the ego's box where neither sample shows it
(at 30 m/s a 0.3 m object travels 3 m a step). Each step interval is therefore screened as a whole:
  1. per interval, the axis-aligned box that holds each candidate's box throughout the interval
     against the one that holds all modes of an agent (and the box around all candidates, first);
  2. per interval, the same boxes for each candidate against each mode, then the separating-axis
     gap at the interval's ends less the relative motion in between (which tells a car in the next
     lane from one in the way);
  3. the separating-axis test over the interval: on each of the four box axes the projections
     overlap during one sub-interval of time, and the boxes overlap at some instant exactly where
     the four sub-intervals meet. This is exact for a translation; a box that also turns is covered
     by its box at the interval's middle heading grown by R |dyaw| / 2 (R its half diagonal), with
     the interval cut into parts until that growth is under ROTATION_TOLERANCE_M;
  4. `fcl.collide` confirms each candidate's earliest hit at the middle of its overlap, with the same
     boxes (and the next hit where it does not); the risk sums every hit mode of each agent.
Stages 1 and 2 over-approximate and stage 3 is exact for translations (pairs within 1 mm of touching
are passed on), so no collision between samples is lost; the oracle tests check the verdicts against
shapely at 0.01 s sub-steps on random scenes, and the benchmark against a plain FCL loop.

The minimum clearance is the exact box-to-box distance at every sample of every near pair (a
vertex of one box to the other box, both ways; pruned by the swept boxes' gap and the
separating-axis gap, lower bounds), so it is never over-estimated; the tests check it against
shapely and FCL.

Stages 1-3 and the clearance run compiled (`screening_kernels`), triple by triple; FCL is called
from here.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import fcl
import numpy as np

from cogad.safety import screening_kernels as kernels
from cogad.safety.densify import DenseTrajectories
from cogad.safety.types import BoxColumn, PredictedAgents

BOX_HEIGHT = 1.0
SAT_SLACK_M = 1e-3  # pairs within this of touching go on to FCL: the test only filters
ROTATION_TOLERANCE_M = 0.05  # the most a turning box is grown by, per part of an interval


@dataclass(frozen=True)
class AgentTracks:
    """The screened agent modes, resampled to the candidates' times.

    xy: (M, S+1, 2); yaw: (M, S+1); length, width: (M,); agent, mode: (M,) indices into the
    PredictedAgents; weight: (M,) confidence x mode probability."""

    xy: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    agent: np.ndarray
    mode: np.ndarray
    weight: np.ndarray

    @property
    def count(self) -> int:
        return int(self.xy.shape[0])

    @functools.cached_property
    def groups(self) -> tuple[np.ndarray, np.ndarray]:
        """(starts, counts): the tracks grouped by agent, the first row and the number of rows of
        each (the rows come agent by agent)."""
        starts = np.flatnonzero(np.r_[True, self.agent[1:] != self.agent[:-1]]) if self.count else np.zeros(0, int)
        return starts, np.diff(np.r_[starts, self.count])

    @functools.cached_property
    def interval_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(tracks, agents): swept_bounds of every track, (S, M, 4), and the bounds that hold all of
        each agent's tracks, (S, G, 4), each as x low, y low, x high, y high, interval first (the
        layout the compiled screening reads in order): computed once, since a tick screens the same
        tracks again and again (the candidates, each verification, each stop)."""
        c, s = self.heading_cos_sin
        return kernels.interval_bounds(self.xy, self.yaw, c, s, 0.5 * self.length, 0.5 * self.width, *self.groups)

    @functools.cached_property
    def heading_cos_sin(self) -> tuple[np.ndarray, np.ndarray]:
        """The cosine and sine (M, S+1) of every heading, computed once (see bounds)."""
        return np.cos(self.yaw), np.sin(self.yaw)

    def first(self, samples: int) -> "AgentTracks":
        """The tracks at their first `samples` times, with this set's bounds and headings cut to them."""
        return self.window(0, samples)

    def window(self, start: int, stop: int) -> "AgentTracks":
        """The tracks at their times start .. stop - 1, with this set's bounds and headings cut to them."""
        part = AgentTracks(self.xy[:, start:stop], self.yaw[:, start:stop], self.length, self.width, self.agent,
                           self.mode, self.weight)
        # a frozen dataclass keeps cached properties in its __dict__, which is where they are set
        samples = part.xy.shape[1]
        intervals = slice(start, start + max(samples - 1, 0))
        part.__dict__["heading_cos_sin"] = tuple(v[:, start:stop] for v in self.heading_cos_sin)
        part.__dict__["groups"] = self.groups
        part.__dict__["interval_bounds"] = tuple(b[intervals] for b in self.interval_bounds)
        return part


def screened_modes(agents: PredictedAgents, min_confidence: float, min_mode_prob: float) -> tuple[np.ndarray, np.ndarray]:
    """(agent, mode) indices of the modes screened: every mode at least min_mode_prob likely and each
    agent's likeliest, of the agents at least min_confidence confident."""
    k = agents.mode_probs.shape[1]
    keep = (agents.mode_probs >= min_mode_prob) | (np.arange(k)[None] == agents.mode_probs.argmax(1)[:, None])
    return np.nonzero(keep & (agents.confidence >= min_confidence)[:, None])


def agent_tracks(agents: PredictedAgents, t: np.ndarray, min_confidence: float, min_mode_prob: float) -> AgentTracks:
    """Agent modes above the thresholds (each confident agent's most likely mode always), linearly
    resampled at times t (t[0] = 0 is the box now). Beyond the forecast an agent keeps the velocity
    of its last forecast step and its last heading (a car that was moving does not stop where its
    forecast ends)."""
    a = agents.futures.shape[0] if agents.count else 0
    if a == 0:
        z = np.zeros(0)
        return AgentTracks(np.zeros((0, len(t), 2)), np.zeros((0, len(t))), z, z, z.astype(int), z.astype(int), z)
    ai, mi = screened_modes(agents, min_confidence, min_mode_prob)
    steps = agents.futures.shape[2]
    knots_t = np.arange(steps + 1) * agents.dt
    now = np.broadcast_to(agents.boxes[ai, None, :BoxColumn.LENGTH], (len(ai), 1, 3))  # x, y, yaw
    path = np.concatenate([now, agents.futures[ai, mi]], axis=1)  # (M, steps+1, 3)
    # a box is the same at yaw and yaw + pi: between forecast steps it turns the lesser way (a forecast
    # heading read off a near-zero displacement can flip by half a turn)
    yaw_path = np.unwrap(path[..., 2], axis=1, period=np.pi)
    tt = np.maximum(t, 0.0)
    idx = np.clip(np.searchsorted(knots_t, tt, side="right") - 1, 0, steps - 1)
    frac = ((tt - knots_t[idx]) / agents.dt)[None, :]  # > 1 past the forecast: extrapolated
    xy = path[:, idx, :2] * (1 - frac[..., None]) + path[:, idx + 1, :2] * frac[..., None]
    held = np.minimum(frac, 1.0)
    yaw = yaw_path[:, idx] * (1 - held) + yaw_path[:, idx + 1] * held
    weight = agents.confidence[ai] * agents.mode_probs[ai, mi]
    return AgentTracks(xy, yaw, agents.boxes[ai, BoxColumn.LENGTH], agents.boxes[ai, BoxColumn.WIDTH], ai, mi, weight)


@dataclass(frozen=True)
class ScreeningResult:
    """Per candidate (N,): collides; first_collision_s (inf if none); hit_agent, hit_mode (-1 if none);
    risk: probability-weighted chance of collision, 1 - prod over agents (1 - conf x sum of hit mode
    probabilities); min_clearance_m: distance beyond the margins to the nearest screened agent (0 when
    colliding, inf when none is near); ttc_s: time to the first collision along the plan (inf if none).
    fcl_calls and timing_s describe the work done. score_clearance_m: the clearance that the score
    rewards (scoring.py): over screen()'s near_term_steps to every screened mode, and over the whole
    plan to each agent's likeliest mode (likeliest_tracks) and to every mode of the agents screen()
    is told the ego follows (min_clearance_m itself where screen() was given no near term)."""

    collides: np.ndarray
    first_collision_s: np.ndarray
    hit_agent: np.ndarray
    hit_mode: np.ndarray
    risk: np.ndarray
    min_clearance_m: np.ndarray
    ttc_s: np.ndarray
    fcl_calls: int
    timing_s: float
    score_clearance_m: np.ndarray | None = None

    def __post_init__(self):
        if self.score_clearance_m is None:
            object.__setattr__(self, "score_clearance_m", self.min_clearance_m)


class _ObjectPool:
    """FCL box objects kept for the life of the process and resized in place (Box.side) for each
    use: python-fcl keeps a few dozen bytes of every CollisionObject it ever built, so making them
    per tick grows the memory of a long-running planner without bound. Not thread-safe: one safety
    layer per thread of control."""

    def __init__(self):
        self.objects: list[tuple[fcl.Box, fcl.CollisionObject]] = []

    def get(self, slot: int, length: float, width: float) -> fcl.CollisionObject:
        while len(self.objects) <= slot:
            box = fcl.Box(1.0, 1.0, BOX_HEIGHT)
            self.objects.append((box, fcl.CollisionObject(box, fcl.Transform())))
        box, obj = self.objects[slot]
        box.side = np.array([length, width, BOX_HEIGHT])
        box.computeLocalAABB()
        return obj


_POOL = _ObjectPool()


class _FclWorld:
    """The FCL objects of one screening call: pool slots 0 (the ego) and 1 (an agent), resized for
    each confirmation (a turning box is confirmed grown as the swept test grew it), and only when its
    size changes. The poses go in through arrays kept per slot and filled in place, and one result
    object serves every call (collide's return value says whether the boxes touch): a confirmation
    then costs about half of what fresh arrays and results cost."""

    def __init__(self):
        self.request = fcl.CollisionRequest()
        self.result = fcl.CollisionResult()
        self.calls = 0
        self._sides: list[tuple[float, float] | None] = [None, None]
        self._translation = [np.zeros(3), np.zeros(3)]
        self._rotation = [np.zeros(4), np.zeros(4)]

    def _placed(self, slot: int, x: float, y: float, yaw: float, length: float, width: float) -> fcl.CollisionObject:
        if self._sides[slot] != (length, width):
            obj = _POOL.get(slot, length, width)
            self._sides[slot] = (length, width)
        else:
            obj = _POOL.objects[slot][1]
        translation, rotation = self._translation[slot], self._rotation[slot]
        translation[0], translation[1] = x, y
        rotation[0], rotation[3] = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        obj.setTranslation(translation)
        obj.setQuatRotation(rotation)
        return obj

    def collide(self, ego_pose: tuple[float, ...], agent_pose: tuple[float, ...]) -> bool:
        """fcl.collide of two boxes, each (x, y, yaw, length, width) in Python floats (this runs once
        per colliding candidate, and numpy's per-call cost on scalars would be most of it). The pair
        is posed in the ego box's own frame, where the ego box stays at the origin: only the agent's
        box moves from one call to the next (contact is the same in any frame)."""
        self.calls += 1
        ex, ey, eyaw, ego_length, ego_width = ego_pose
        ax, ay, ayaw, agent_length, agent_width = agent_pose
        if self._sides[0] != (ego_length, ego_width):
            self._placed(0, 0.0, 0.0, 0.0, ego_length, ego_width)
        c, s = math.cos(eyaw), math.sin(eyaw)
        dx, dy = ax - ex, ay - ey
        agent = self._placed(1, c * dx + s * dy, c * dy - s * dx, ayaw - eyaw, agent_length, agent_width)
        return fcl.collide(_POOL.objects[0][1], agent, self.request, self.result) > 0


def screen(ego: DenseTrajectories, tracks: AgentTracks, ego_length: float, ego_width: float,
           near_distance: float = 2.0, near_term_steps: int | None = None,
           followed: np.ndarray | None = None) -> ScreeningResult:
    """Screen every candidate (N) against every track (M) over every interval between samples (the
    present included: a collision right after now counts), continuously; clearances at every sample
    but the present. With near_term_steps also the score's clearance (ScreeningResult): every track
    over samples 1..near_term_steps, and over all of them each agent's likeliest track and the tracks
    that followed (M,) bool marks (the cars the ego follows)."""
    started = time.perf_counter()
    n, s1 = ego.xy.shape[:2]
    steps = s1 - 1
    m = tracks.count
    collides = np.zeros(n, bool)
    first = np.full(n, np.inf)
    hit_agent = np.full(n, -1)
    hit_mode = np.full(n, -1)
    risk = np.zeros(n)
    clearance = np.full(n, np.inf)
    if n == 0 or m == 0 or steps < 1:
        return ScreeningResult(collides, first, hit_agent, hit_mode, risk, clearance, first.copy(), 0,
                               time.perf_counter() - started)
    reach = near_distance  # pairs this close are kept for the clearance
    # 1-2. per interval, the axis-aligned box that holds each candidate's box throughout it (grown by
    # the near distance, so near pairs survive too) against the one that holds all screened modes of
    # one agent, then against each of its modes, then the interval gap: compiled
    # (screening_kernels.pair_triples), every triple tested once and dropped at its first separation
    starts, counts = tracks.groups
    track_bounds, agent_bounds = tracks.interval_bounds
    ego_cos_sin = np.cos(ego.yaw), np.sin(ego.yaw)  # once, for the bounds and the pair tests
    ego_bounds, _ = kernels.interval_bounds(ego.xy, ego.yaw, *ego_cos_sin, np.full(n, 0.5 * ego_length),
                                            np.full(n, 0.5 * ego_width))  # (S, N, 4)
    flat = _FlatPoses(ego, tracks, ego_length, ego_width, ego_cos_sin)
    near_c, near_t, near_k, gap, touch, end_separation = kernels.pair_triples(
        ego_bounds, track_bounds, starts, counts, agent_bounds, flat.ex, flat.ey, flat.eyaw, flat.ec, flat.es,
        flat.tx, flat.ty, flat.tyaw, flat.tc, flat.ts, *flat.half_ego, flat.half_length, flat.half_width, reach,
        SAT_SLACK_M)
    world = _FclWorld()
    scored = None  # the score's clearance, where it differs from the clearance
    if len(near_c):
        # 3-4. the separating-axis test over the interval, then FCL confirms
        ci, ti, ki = near_c[touch], near_t[touch], near_k[touch]
        _collisions(world, flat, ego, tracks, ci, ti, ki, end_separation, ego_length, ego_width, collides, first,
                    hit_agent, hit_mode, risk)
        # clearance of the collision-free candidates at each interval's end sample, branch and bound
        # on lower bounds only (screening_kernels.clearances), so it is exact
        def least_distance(rows) -> np.ndarray:
            return kernels.clearances(near_c[rows], near_t[rows], near_k[rows], gap[rows], collides, flat.ex, flat.ey,
                                      flat.ec, flat.es, flat.tx, flat.ty, flat.tc, flat.ts, *flat.half_ego,
                                      flat.half_length, flat.half_width, flat.s1, n)

        clearance = least_distance(slice(None))
        if near_term_steps is not None and near_term_steps < steps:
            whole = likeliest_tracks(tracks)
            if followed is not None:
                whole |= np.asarray(followed, bool)
            scored = least_distance((near_k < near_term_steps) | whole[near_t])  # interval k ends at sample k + 1
    clearance[collides] = 0.0
    if scored is None:
        scored = clearance
    else:
        scored[collides] = 0.0
    return ScreeningResult(collides, first, hit_agent, hit_mode, risk, clearance, first.copy(), world.calls,
                           time.perf_counter() - started, scored)


def likeliest_tracks(tracks: AgentTracks) -> np.ndarray:
    """(M,) bool: each agent's likeliest screened mode, one per agent: the first of equally likely
    ones, which for the sensor's agents is the measured speed (its spread modes come after it)."""
    mask = np.zeros(tracks.count, bool)
    for start, count in zip(*tracks.groups):
        mask[start + int(np.argmax(tracks.weight[start:start + count]))] = True
    return mask


def swept_bounds(xy: np.ndarray, yaw: np.ndarray, length, width) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (X, S, 2): per interval between samples (xy (X, S+1, 2), yaw (X, S+1)) the
    axis-aligned box that holds the oriented box (length, width: one per row, (X,) or (X, 1), or one
    for all) at every instant of the interval, its centre and heading moving linearly. The box's half
    extent along x, a |cos| + b |sin| of its heading, changes by at most its half diagonal R per
    radian, and every heading of the interval lies within |dyaw| / 2 of one of its ends: the larger
    end extent plus R |dyaw| / 2 holds it throughout (screening_kernels.interval_bounds, which the
    screening reads interval first)."""
    rows = len(xy)

    def per_row(size) -> np.ndarray:
        size = np.asarray(size, float)
        return np.broadcast_to(size[:, 0] if size.ndim == 2 else size, (rows,))

    bounds, _ = kernels.interval_bounds(xy, yaw, np.cos(yaw), np.sin(yaw), 0.5 * per_row(length), 0.5 * per_row(width))
    bounds = bounds.transpose(1, 0, 2)
    return bounds[..., :2], bounds[..., 2:]


class _FlatPoses:
    """The candidates' and the tracks' poses as flat columns, with each pose's cosine and sine
    computed once, as the compiled pair tests (screening_kernels) take them: they run on hundreds of
    thousands of (candidate, track, sample) triples, and trigonometry per triple would cost more than
    the tests themselves. Sample k of candidate c is row c * S1 + k, of track t row t * S1 + k."""

    def __init__(self, ego: DenseTrajectories, tracks: AgentTracks, ego_length: float, ego_width: float,
                 ego_cos_sin: tuple[np.ndarray, np.ndarray]):
        self.s1 = ego.xy.shape[1]
        self.ex, self.ey, self.eyaw = ego.xy[..., 0].ravel(), ego.xy[..., 1].ravel(), ego.yaw.ravel()
        self.tx, self.ty, self.tyaw = tracks.xy[..., 0].ravel(), tracks.xy[..., 1].ravel(), tracks.yaw.ravel()
        self.ec, self.es = (v.ravel() for v in ego_cos_sin)
        self.tc, self.ts = (v.ravel() for v in tracks.heading_cos_sin)
        self.half_ego = (0.5 * ego_length, 0.5 * ego_width)
        self.half_length, self.half_width = 0.5 * tracks.length, 0.5 * tracks.width


def swept_overlap(a0, a1, yaw_a0, yaw_a1, length_a, width_a, b0, b1, yaw_b0, yaw_b1, length_b, width_b,
                  slack: float = 0.0):
    """(hit (P,), first (P,), last (P,)): whether boxes A and B, each moving linearly from pose 0 to
    pose 1 (centres (P, 2), yaws (P,), sizes (P,) or one for all), overlap at some instant, and the
    fractions of the motion between which they do (first > last where they never do): stage 3, as
    the screening runs it (screening_kernels.swept_overlap)."""
    p = len(np.asarray(a0))
    first, last = kernels.swept_overlap(
        *(np.broadcast_to(np.asarray(v, float), (p, 2)) for v in (a0, a1)),
        *(np.broadcast_to(np.asarray(v, float), (p,)) for v in (yaw_a0, yaw_a1, length_a, width_a)),
        *(np.broadcast_to(np.asarray(v, float), (p, 2)) for v in (b0, b1)),
        *(np.broadcast_to(np.asarray(v, float), (p,)) for v in (yaw_b0, yaw_b1, length_b, width_b)), slack)
    return first <= last, first, last


def _collisions(world: "_FclWorld", flat: _FlatPoses, ego: DenseTrajectories, tracks: AgentTracks, ci, ti, ki,
                end_separation, ego_length: float, ego_width: float, collides, first, hit_agent, hit_mode, risk) -> None:
    """Stages 3 and 4 on the (candidate, track, interval) triples that stages 1-2 could not separate.

    A (candidate, track) that overlaps at a sample collides there already; only the intervals up to
    its first such sample can hold an earlier contact, so the swept test runs on those alone (a car
    parked ahead is not swept interval after interval). The swept separating-axis test then gives
    every colliding (candidate, track) and its first contact (screening_kernels.swept_hits); FCL
    confirms each candidate's earliest hit (the next one where it does not: rarely, the swept test
    is exact for translations), and the risk sums the hit modes of each agent.
    end_separation: the separating-axis gap of each triple at its interval's end sample."""
    if len(ci) == 0:
        return
    dt = float(ego.t[1] - ego.t[0])
    c, t_, when, ego_boxes, agent_boxes = kernels.swept_hits(
        ci, ti, ki, end_separation, flat.ex, flat.ey, flat.eyaw, flat.tx, flat.ty, flat.tyaw, ego_length, ego_width,
        tracks.length, tracks.width, flat.s1, dt, tracks.count, SAT_SLACK_M, ROTATION_TOLERANCE_M)
    if len(c) == 0:
        return
    # the hits come grouped by candidate, earliest first: FCL confirms each group's hits in turn, up to
    # the first it confirms, and takes the boxes as Python floats (one call at a time)
    group_starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]]).tolist() + [len(c)]
    for start, stop in zip(group_starts[:-1], group_starts[1:]):
        for j in range(start, stop):
            if world.collide(ego_boxes[j].tolist(), agent_boxes[j].tolist()):
                cand, track = int(c[j]), int(t_[j])
                first[cand], hit_agent[cand], hit_mode[cand] = when[j], tracks.agent[track], tracks.mode[track]
                collides[cand] = True
                break
    # the risk of each colliding candidate: 1 - prod over agents (1 - the summed weight of its hit modes)
    hit = collides[c]
    if hit.any():
        agents = int(tracks.agent.max()) + 1
        per_agent = np.zeros((len(collides), agents))
        np.add.at(per_agent, (c[hit], tracks.agent[t_[hit]]), tracks.weight[t_[hit]])
        colliding = np.flatnonzero(collides)
        risk[colliding] = 1.0 - np.prod(1.0 - np.minimum(per_agent[colliding], 1.0), axis=1)


def step_clearance(one: DenseTrajectories, tracks: AgentTracks, ego_length: float, ego_width: float,
                   within: float = 5.0) -> np.ndarray:
    """(S,) the exact distance [m] from one trajectory's box at each sample 1..S to the nearest track,
    where one is nearer than `within` (inf elsewhere and without tracks): where along the candidate
    the agents are near."""
    steps = one.xy.shape[1] - 1
    if tracks.count == 0 or steps < 1:
        return np.full(max(steps, 0), np.inf)
    k = np.arange(1, steps + 1)
    # the exact distance only for the tracks whose circumscribed circles come within `within` of the
    # trajectory's at some sample
    offset = tracks.xy[:, k] - one.xy[0, k][None]
    centre_gap = (np.sqrt(offset[..., 0] ** 2 + offset[..., 1] ** 2)
                  - 0.5 * np.hypot(ego_length, ego_width) - 0.5 * np.hypot(tracks.length, tracks.width)[:, None])
    near = np.flatnonzero(centre_gap.min(axis=1) < within)
    if len(near) == 0:
        return np.full(steps, np.inf)
    distance = box_distance(one.xy[0, k][:, None], one.yaw[0, k][:, None], ego_length, ego_width,
                            tracks.xy[near][:, k].transpose(1, 0, 2), tracks.yaw[near][:, k].T, tracks.length[near][None],
                            tracks.width[near][None])
    return np.where(centre_gap[near].min(axis=0) < within, distance.min(axis=1), np.inf)


def box_distance(xy_a, yaw_a, length_a, width_a, xy_b, yaw_b, length_b, width_b) -> np.ndarray:
    """Exact distance [m] between pairs of oriented boxes, broadcast over leading dimensions (0
    where the separating-axis test finds them touching, else the least distance from a corner of
    either box to the other: for two separate convex polygons the nearest points are a vertex of
    one and the other's boundary), as the screening's clearance measures it
    (screening_kernels.distance)."""
    xy_a, xy_b = np.asarray(xy_a, float), np.asarray(xy_b, float)
    yaw_a, yaw_b = np.asarray(yaw_a, float), np.asarray(yaw_b, float)
    columns = np.broadcast_arrays(xy_a[..., 0], xy_a[..., 1], np.cos(yaw_a), np.sin(yaw_a),
                                  0.5 * np.asarray(length_a, float), 0.5 * np.asarray(width_a, float),
                                  xy_b[..., 0], xy_b[..., 1], np.cos(yaw_b), np.sin(yaw_b),
                                  0.5 * np.asarray(length_b, float), 0.5 * np.asarray(width_b, float))
    return kernels.distances(*(c.ravel() for c in columns)).reshape(columns[0].shape)
