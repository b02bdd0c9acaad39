"""Interchangeable planners behind one interface (the nuPlan habit): set up once, then one call per
tick from an Observation to a PlannerStep.

  expert             highway-env's IDM/MOBIL vehicle, the data's teacher (it drives itself)
  constant-velocity  lane keeping on the route's lane centre at the current speed
  cogad-raw          the network's trajectory under the inference mode, only densified for tracking
  cogad-safe         the network followed by the safety layer (screening the network's own predicted
                     agents, or the simulator's ground truth with truth_agents=True, for diagnosis)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cogad.closed_loop.controller import TrackedPath
from cogad.closed_loop.simulator import Observation
from cogad.stack import NetworkPlanner
from safety.densify import densify
from safety.handoff import Trajectory

PLANNERS = ("expert", "constant-velocity", "cogad-raw", "cogad-safe")
HANDOFF_DT = 0.05
HANDOFF_S = 5.0


@dataclass(frozen=True)
class PlannerStep:
    """path: what the controller tracks (None when the planner drives the simulator itself); raw: the
    network's own plan (T, 2) where there is one; status and reasons of the safety layer; timings_s."""

    path: TrackedPath | None
    raw: np.ndarray | None = None
    status: str = ""
    reasons: tuple[str, ...] = ()
    timings_s: dict = field(default_factory=dict)


def _extend(t: np.ndarray, x: np.ndarray, y: np.ndarray, speed: np.ndarray) -> TrackedPath:
    """Continue a path straight along its last heading at its last speed up to HANDOFF_S."""
    if t[-1] < HANDOFF_S:
        heading = np.arctan2(y[-1] - y[-2], x[-1] - x[-2]) if len(x) > 1 and np.hypot(x[-1] - x[-2], y[-1] - y[-2]) > 1e-6 else 0.0
        extra = np.arange(t[-1] + HANDOFF_DT, HANDOFF_S + 1e-9, HANDOFF_DT)
        d = speed[-1] * (extra - t[-1])
        t = np.r_[t, extra]
        x = np.r_[x, x[-1] + d * np.cos(heading)]
        y = np.r_[y, y[-1] + d * np.sin(heading)]
        speed = np.r_[speed, np.full(len(extra), speed[-1])]
    accel = np.gradient(speed, t) if len(t) > 1 else np.zeros_like(t)
    return TrackedPath(t, x, y, speed, accel)


class ExpertPlanner:
    name = "expert"
    drives_itself = True

    def plan(self, obs: Observation) -> PlannerStep:
        return PlannerStep(None, status="expert")


class ConstantVelocityPlanner:
    name = "constant-velocity"
    drives_itself = False

    def plan(self, obs: Observation) -> PlannerStep:
        start = time.perf_counter()
        line = obs.centreline
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=-1))]
        t = np.arange(0.0, HANDOFF_S + 1e-9, HANDOFF_DT)
        s = np.minimum(obs.ego.speed * t, arc[-1])
        x, y = np.interp(s, arc, line[:, 0]), np.interp(s, arc, line[:, 1])
        path = TrackedPath(t, x, y, np.full_like(t, obs.ego.speed), np.zeros_like(t))
        return PlannerStep(path, status="lane_keeping", timings_s={"planner": time.perf_counter() - start})


class CogadRawPlanner:
    """The network's plan, densified from the current state (cubic spline, as the safety layer's step 2)
    and continued at its final speed; nothing else is done to it."""

    name = "cogad-raw"
    drives_itself = False

    def __init__(self, network: NetworkPlanner):
        self.network = network

    def plan(self, obs: Observation) -> PlannerStep:
        start = time.perf_counter()
        out = self.network.network(obs.raster, obs.command, obs.ego.speed)
        _, _, traj = out.select(self.network.mode, self.network.temperature, self.network.generator)
        raw = traj[0].numpy().astype(float)
        network_s = time.perf_counter() - start
        dense = densify(raw[None], 0.5, obs.ego.speed, HANDOFF_DT, 3.0)
        path = _extend(dense.t, dense.xy[0, :, 0], dense.xy[0, :, 1], np.maximum(dense.speed[0], 0.0))
        return PlannerStep(path, raw, "raw", timings_s={"network": network_s, "planner": time.perf_counter() - start})


class CogadSafePlanner:
    """The network and the safety layer, with the map's road boundaries and the route's lane (where
    a fallback stops), and the last hand-off carried into each tick by odometry (the layer follows
    it again when no new candidate passes)."""

    name = "cogad-safe"
    drives_itself = False

    def __init__(self, network: NetworkPlanner, truth_agents: bool = False, use_boundaries: bool = True):
        self.network = network
        self.truth_agents = truth_agents
        self.use_boundaries = use_boundaries
        self._last: tuple[Trajectory, Observation] | None = None

    def _previous(self, obs: Observation) -> Trajectory | None:
        """The last hand-off seen from this tick: the ego's motion since then, in the last frame."""
        if self._last is None:
            return None
        handoff, then = self._last
        dx, dy = obs.pose.x - then.pose.x, obs.pose.y - then.pose.y
        c, s = np.cos(then.pose.yaw), np.sin(then.pose.yaw)
        return handoff.moved(c * dx + s * dy, -s * dx + c * dy, obs.pose.yaw - then.pose.yaw, obs.time_s - then.time_s)

    def plan(self, obs: Observation) -> PlannerStep:
        result = self.network.plan(obs.raster, obs.command, obs.ego, obs.boundaries if self.use_boundaries else None,
                                   obs.truth_agents if self.truth_agents else None, self._previous(obs), obs.centreline)
        h = result.handoff
        self._last = (h, obs)
        path = TrackedPath(h.t, h.x, h.y, h.speed, h.accel)
        return PlannerStep(path, result.raw, h.status.value, h.reasons, dict(h.timings_s))
