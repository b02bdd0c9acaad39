"""Step 3: collision screening of every candidate against every likely agent mode with python-fcl.

A box-box `fcl.collide` costs a few microseconds, but a Python loop over the 1.6 million
(candidate, step, agent mode) pairs of a busy scene costs seconds, so vectorised numpy decides which
pairs FCL must see, in four stages:
  1. per step, the axis-aligned box of each candidate against the box around all modes of an agent;
  2. per step, the circumscribed circles of the two boxes;
  3. per step, a cover of each box by discs along its length (a 5 x 2 m box by three discs of 1.3 m),
     whose distance is a lower bound of the boxes' distance;
  4. a separating-axis test on the four box axes, which no overlapping pair can fail.
Only pairs left after stage 4 go to `fcl.collide`, in time order, stopping at the first confirmed
hit of each (candidate, agent mode). Stages 1 to 3 over-approximate the boxes and stage 4 is exact
up to rounding (pairs within 1 mm of touching are passed on), so no collision is lost; the oracle
tests check the verdicts against shapely on random scenes, and the benchmark against a plain FCL loop.

The minimum clearance comes from FCL too. Each near (candidate, agent mode) pair is taken at its step
of closest approach (by circle gap, which follows the box distance closely for smooth motion); the
disc bounds order a candidate's pairs, and `fcl.distance` is called on them in that order until no
remaining bound can beat the best exact distance (branch and bound, capped at MAX_DISTANCE_QUERIES
queries a candidate).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import fcl
import numpy as np

from cogad.safety.densify import DenseTrajectories
from cogad.safety.geometry import boxes_may_touch
from cogad.safety.types import BoxColumn, PredictedAgents

DISCS = 3
MAX_DISTANCE_QUERIES = 3
BOX_HEIGHT = 1.0
SAT_SLACK_M = 1e-3  # pairs within this of touching go on to FCL: the test only filters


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


def agent_tracks(agents: PredictedAgents, t: np.ndarray, min_confidence: float, min_mode_prob: float) -> AgentTracks:
    """Agent modes above the thresholds (each confident agent's most likely mode always), linearly
    resampled at times t (t[0] = 0 is the box now; beyond the forecast the last pose is held)."""
    a, k = agents.futures.shape[:2] if agents.count else (0, 0)
    if a == 0:
        z = np.zeros(0)
        return AgentTracks(np.zeros((0, len(t), 2)), np.zeros((0, len(t))), z, z, z.astype(int), z.astype(int), z)
    confident = agents.confidence >= min_confidence
    keep = (agents.mode_probs >= min_mode_prob) | (np.arange(k)[None] == agents.mode_probs.argmax(1)[:, None])
    keep &= confident[:, None]
    ai, mi = np.nonzero(keep)
    steps = agents.futures.shape[2]
    knots_t = np.arange(steps + 1) * agents.dt
    now = np.broadcast_to(agents.boxes[ai, None, :BoxColumn.LENGTH], (len(ai), 1, 3))  # x, y, yaw
    path = np.concatenate([now, agents.futures[ai, mi]], axis=1)  # (M, steps+1, 3)
    yaw_path = np.unwrap(path[..., 2], axis=1)
    tt = np.clip(t, 0.0, knots_t[-1])
    idx = np.clip(np.searchsorted(knots_t, tt, side="right") - 1, 0, steps - 1)
    frac = ((tt - knots_t[idx]) / agents.dt)[None, :]
    xy = path[:, idx, :2] * (1 - frac[..., None]) + path[:, idx + 1, :2] * frac[..., None]
    yaw = yaw_path[:, idx] * (1 - frac) + yaw_path[:, idx + 1] * frac
    weight = agents.confidence[ai] * agents.mode_probs[ai, mi]
    return AgentTracks(xy, yaw, agents.boxes[ai, BoxColumn.LENGTH], agents.boxes[ai, BoxColumn.WIDTH], ai, mi, weight)


@dataclass(frozen=True)
class ScreeningResult:
    """Per candidate (N,): collides; first_collision_s (inf if none); hit_agent, hit_mode (-1 if none);
    risk: probability-weighted chance of collision, 1 - prod over agents (1 - conf x sum of hit mode
    probabilities); min_clearance_m: distance beyond the margins to the nearest screened agent (0 when
    colliding, inf when none is near); ttc_s: time to the first collision along the plan (inf if none).
    fcl_calls and timing_s describe the work done."""

    collides: np.ndarray
    first_collision_s: np.ndarray
    hit_agent: np.ndarray
    hit_mode: np.ndarray
    risk: np.ndarray
    min_clearance_m: np.ndarray
    ttc_s: np.ndarray
    fcl_calls: int
    timing_s: float


def _disc_centres(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Centres (..., DISCS, 2) of the discs that cover boxes along their length."""
    offsets = (np.arange(DISCS) + 0.5) / DISCS - 0.5  # -1/3, 0, 1/3 of the length
    along = np.asarray(length)[..., None] * offsets  # (..., DISCS)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], -1)  # (..., 2)
    return xy[..., None, :] + along[..., None] * heading[..., None, :]


def _disc_bound(ego: DenseTrajectories, tracks: AgentTracks, ci, ti, si, ego_length: float, ego_width: float) -> np.ndarray:
    """Lower bound (P,) [m] of the distance between the ego box and the agent box of pairs
    (candidate ci, track ti, step si), from disc covers. float32 halves the cost; it only filters
    and orders, the verdicts and distances come from FCL in float64."""
    ego_d = _disc_centres(ego.xy[ci, si].astype(np.float32), ego.yaw[ci, si].astype(np.float32),
                          np.full(len(ci), ego_length, np.float32))  # (P, D, 2)
    agt_d = _disc_centres(tracks.xy[ti, si].astype(np.float32), tracks.yaw[ti, si].astype(np.float32),
                          tracks.length[ti].astype(np.float32))
    centre_gap = np.sqrt(((ego_d[:, :, None] - agt_d[:, None]) ** 2).sum(-1).min((1, 2))).astype(float)
    return np.maximum(centre_gap - _disc_radius(ego_length, ego_width) - _disc_radius(tracks.length[ti], tracks.width[ti]), 0.0)


def _disc_radius(length, width) -> np.ndarray:
    return np.hypot(np.asarray(length) / (2 * DISCS), np.asarray(width) / 2)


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


class _LazyObjects:
    """The tracks' FCL objects, taken from the pool on first use: most tracks never reach FCL."""

    def __init__(self, tracks: AgentTracks):
        self.tracks = tracks
        self.objects: dict[int, fcl.CollisionObject] = {}

    def __getitem__(self, track: int) -> fcl.CollisionObject:
        obj = self.objects.get(track)
        if obj is None:
            obj = self.objects[track] = _POOL.get(len(self.objects) + 1, float(self.tracks.length[track]),
                                                  float(self.tracks.width[track]))
        return obj


class _FclWorld:
    """FCL objects of one screening call: slot 0 of the pool for the (inflated) ego, the next for the tracks."""

    def __init__(self, ego_length: float, ego_width: float, tracks: AgentTracks):
        self.ego = _POOL.get(0, ego_length, ego_width)
        self.agents = _LazyObjects(tracks)
        self.request = fcl.CollisionRequest()
        self.distance_request = fcl.DistanceRequest()
        self.calls = 0

    @staticmethod
    def poses(xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Translations (P, 3) and rotation quaternions (P, 4) [w, x, y, z] of planar poses, computed
        in one vectorised pass: building them per call in Python is what makes FCL loops slow."""
        trans = np.zeros((len(yaw), 3))
        trans[:, :2] = xy
        quat = np.zeros((len(yaw), 4))
        quat[:, 0], quat[:, 3] = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
        return trans, quat

    @staticmethod
    def place(obj: fcl.CollisionObject, translation: np.ndarray, quaternion: np.ndarray) -> None:
        obj.setTranslation(translation)
        obj.setQuatRotation(quaternion)

    def collide(self, track: int) -> bool:
        self.calls += 1
        return fcl.collide(self.ego, self.agents[track], self.request, fcl.CollisionResult()) > 0

    def distance(self, track: int) -> float:
        self.calls += 1
        return float(fcl.distance(self.ego, self.agents[track], self.distance_request, fcl.DistanceResult()))


def screen(ego: DenseTrajectories, tracks: AgentTracks, ego_length: float, ego_width: float,
           near_distance: float = 2.0) -> ScreeningResult:
    """Screen every candidate (N) against every track (M) at every step but the present."""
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
    ego_r = 0.5 * np.hypot(ego_length, ego_width)
    agent_r = 0.5 * np.hypot(tracks.length, tracks.width)
    reach = near_distance  # pairs this close are kept for the clearance

    # 1. per step, each candidate's box (grown by the near distance, so near pairs survive too)
    # against the box that holds all screened modes of one agent; tracks are grouped by agent
    starts = np.flatnonzero(np.r_[True, tracks.agent[1:] != tracks.agent[:-1]])
    counts = np.diff(np.r_[starts, m])
    lo = np.minimum.reduceat(tracks.xy[:, 1:] - agent_r[:, None, None], starts, axis=0)  # (G, S, 2)
    hi = np.maximum.reduceat(tracks.xy[:, 1:] + agent_r[:, None, None], starts, axis=0)
    grow = ego_r + reach
    # first per step against the box around all candidates, which drops most (step, agent) pairs
    all_lo = ego.xy[:, 1:].min(0) - grow  # (S, 2)
    all_hi = ego.xy[:, 1:].max(0) + grow
    live_s, live_g = np.nonzero(((all_lo[None] <= hi) & (lo <= all_hi[None])).all(-1).T)  # (step - 1, group)
    e = ego.xy[:, 1 + live_s]  # (N, L, 2)
    overlap = ((e + grow >= lo[live_g, live_s][None]) & (e - grow <= hi[live_g, live_s][None])).all(-1)  # (N, L)
    ci, li = np.nonzero(overlap)
    si, gi = live_s[li], live_g[li]  # (candidate, step - 1, agent group)
    world = _FclWorld(ego_length, ego_width, tracks)
    if len(ci):
        # 2. per step circles, for every screened mode of the agents that passed
        reps = counts[gi]
        first_track = np.repeat(starts[gi], reps)
        ti = first_track + (np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps))
        ci = np.repeat(ci, reps)
        si = np.repeat(si, reps) + 1
        gap = np.linalg.norm(ego.xy[ci, si] - tracks.xy[ti, si], axis=-1) - ego_r - agent_r[ti]
        # 3-4. where the circles touch: disc covers, then the separating-axis test, then FCL confirms
        t_ = np.flatnonzero(gap <= 0.0)
        bound_t = _disc_bound(ego, tracks, ci[t_], ti[t_], si[t_], ego_length, ego_width)
        t_ = t_[bound_t <= 1e-3]
        touching = t_[boxes_may_touch(ego.xy[ci[t_], si[t_]], ego.yaw[ci[t_], si[t_]], ego_length, ego_width,
                                       tracks.xy[ti[t_], si[t_]], tracks.yaw[ti[t_], si[t_]], tracks.length[ti[t_]],
                                       tracks.width[ti[t_]], slack=SAT_SLACK_M)]
        _confirm_collisions(world, ego, tracks, ci[touching], ti[touching], si[touching], collides, first, hit_agent,
                            hit_mode, risk)
        # clearance of the collision-free candidates: each near (candidate, agent mode) pair at its
        # step of closest approach (by circle gap), with its disc bound
        near = np.flatnonzero((gap < reach) & ~collides[ci])
        order = near[np.lexsort((gap[near], ti[near], ci[near]))]
        keep = order[np.r_[True, (ci[order][1:] != ci[order][:-1]) | (ti[order][1:] != ti[order][:-1])]] if len(order) else order
        ci, ti, si = ci[keep], ti[keep], si[keep]
        bound = _disc_bound(ego, tracks, ci, ti, si, ego_length, ego_width)
        _clearances(world, ego, tracks, ci, ti, si, bound, clearance)
    clearance[collides] = 0.0
    return ScreeningResult(collides, first, hit_agent, hit_mode, risk, clearance, first.copy(), world.calls,
                           time.perf_counter() - started)


def _confirm_collisions(world: _FclWorld, ego: DenseTrajectories, tracks: AgentTracks, ci, ti, si, collides, first,
                        hit_agent, hit_mode, risk) -> None:
    """FCL on the disc-touching pairs in time order; one confirmed hit per (candidate, track) suffices."""
    if len(ci) == 0:
        return
    order = np.lexsort((si, ti, ci))
    ci, ti, si = ci[order], ti[order], si[order]
    # one group per (candidate, track), steps in time order; the separating-axis test is exact, so
    # FCL normally confirms a group's first step and the rest of the group is never visited
    starts = np.flatnonzero(np.r_[True, (ci[1:] != ci[:-1]) | (ti[1:] != ti[:-1])])
    ends = np.r_[starts[1:], len(ci)]
    hit_weight: dict[int, dict[int, float]] = {}
    dt = float(ego.t[1] - ego.t[0])
    ego_t, ego_q = world.poses(ego.xy[ci, si], ego.yaw[ci, si])
    agent_t, agent_q = world.poses(tracks.xy[ti, si], tracks.yaw[ti, si])
    steps = si.tolist()
    for a, b in zip(starts.tolist(), ends.tolist()):
        c, tr = int(ci[a]), int(ti[a])
        obj = world.agents[tr]
        for j in range(a, b):
            s = steps[j]
            world.place(world.ego, ego_t[j], ego_q[j])
            world.place(obj, agent_t[j], agent_q[j])
            if world.collide(tr):
                agent = int(tracks.agent[tr])
                per_agent = hit_weight.setdefault(c, {})
                per_agent[agent] = per_agent.get(agent, 0.0) + float(tracks.weight[tr])
                t_hit = s * dt
                if t_hit < first[c]:
                    first[c], hit_agent[c], hit_mode[c] = t_hit, agent, int(tracks.mode[tr])
                collides[c] = True
                break
    for c, per_agent in hit_weight.items():
        risk[c] = 1.0 - np.prod([1.0 - min(w, 1.0) for w in per_agent.values()])


def _clearances(world: _FclWorld, ego: DenseTrajectories, tracks: AgentTracks, ci, ti, si, bound, clearance) -> None:
    """Exact minimum FCL distance per candidate of the near pairs given (those of the collision-free
    candidates), branch and bound over the lower bounds."""
    if len(ci) == 0:
        return
    order = np.lexsort((bound, ci))
    ci, ti, si, bound = ci[order], ti[order], si[order], bound[order]
    starts = np.flatnonzero(np.r_[True, ci[1:] != ci[:-1]])
    ends = np.r_[starts[1:], len(ci)]
    # only each candidate's first MAX_DISTANCE_QUERIES pairs (by bound) can be queried
    rank = np.arange(len(ci)) - np.repeat(starts, ends - starts)
    head = np.flatnonzero(rank < MAX_DISTANCE_QUERIES)
    ego_t, ego_q = world.poses(ego.xy[ci[head], si[head]], ego.yaw[ci[head], si[head]])
    agent_t, agent_q = world.poses(tracks.xy[ti[head], si[head]], tracks.yaw[ti[head], si[head]])
    slot = {int(j): k for k, j in enumerate(head)}
    bounds, track_list = bound.tolist(), ti.tolist()
    for a, b in zip(starts.tolist(), ends.tolist()):
        best = np.inf
        for j in range(a, min(b, a + MAX_DISTANCE_QUERIES)):
            if bounds[j] >= best:
                break
            k = slot[j]
            world.place(world.ego, ego_t[k], ego_q[k])
            world.place(world.agents[track_list[j]], agent_t[k], agent_q[k])
            best = min(best, max(world.distance(track_list[j]), 0.0))
        clearance[ci[a]] = best if np.isfinite(best) else bounds[a]
