"""Step 6a: the fail-safe check (the fail-safe trajectories of Pek and Althoff). Verification proves a
plan collision-free against this tick's forecast; the check keeps a way out when the next tick's
forecast differs. A verified plan is handed off only where an emergency stop still branches off it
one control period from now (SafetyConfig.failsafe_period_s) without running into an agent the car
follows, so that at the next tick, where the plan no longer verifies, the stop that the fallback then
takes still exists under what is known now.

Traced in the closed loop: a lane change at 19 m/s past a car 9 m ahead that was braking verified
against its constant-speed forecast, while the stop branching off it 0.1 s later already ran into
the car's slower modes; followed for 0.6 s, it left no stop at all, and the car rear-ended.

Which agents count: those ahead of the ego now (their centre in front of its own) and heading its
way (within FOLLOWED_HEADING_RAD): the ones a stop in the lane would run into from behind. Crossing
traffic and cars behind run into a stopped car, not the other way round, and would make the check
refuse every plan at a junction or in traffic. Where the stop from now runs into a followed agent
too, no plan keeps a stop, and the check is waived (FAILSAFE_WAIVED): the plan is judged as
verification judged it.
"""
from __future__ import annotations

import functools
import time

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.context import TickContext
from cogad.safety.fallback import Fallback
from cogad.safety.geometry import wrap_angle
from cogad.safety.handoff import Trajectory
from cogad.safety.screening import AgentTracks, screen
from cogad.safety.types import EgoState

FOLLOWED_HEADING_RAD = np.pi / 3  # (60 deg) an agent heading farther from the ego's is not followed
FAILSAFE_FAILS = "failsafe_stop_collides"  # a verified plan's branch stop runs into a followed agent
FAILSAFE_WAIVED = "failsafe_waived:stop_collides_now"  # no stop from now is free either
NEAR_CHUNK = 10  # samples per stretch of time in which an agent must come near the stop to be screened


def followed_rows(tracks: AgentTracks) -> np.ndarray:
    """The rows of the agents the ego follows: ahead of it now and heading its way (in the ego frame,
    at the tracks' first sample)."""
    if tracks.count == 0:
        return np.zeros(0, int)
    keep = (tracks.xy[:, 0, 0] > 0.0) & (np.abs(wrap_angle(tracks.yaw[:, 0])) < FOLLOWED_HEADING_RAD)
    return np.flatnonzero(keep)


def rows_of(tracks: AgentTracks, rows: np.ndarray, start: int = 0) -> AgentTracks:
    """Those rows of the tracks, from sample `start` on."""
    return AgentTracks(tracks.xy[rows, start:], tracks.yaw[rows, start:], tracks.length[rows], tracks.width[rows],
                       tracks.agent[rows], tracks.mode[rows], tracks.weight[rows])


class FailSafe:
    """The check for one tick. tracks: the agents at the fallback's times (0, dt, ... the hand-off's
    horizon); lane: the centre line the stops follow, as validate.usable_lane returns it (None: the
    current path); ego: the ego now.
    The stop from now is planned and screened once, and only where a branch fails."""

    def __init__(self, fallbacks: Fallback, config: SafetyConfig, screen_box: tuple[float, float],
                 tracks: AgentTracks, lane: np.ndarray | None, ego: EgoState, ctx: TickContext):
        self.fallbacks, self.config, self.screen_box, self.lane, self.ego, self.ctx = \
            fallbacks, config, screen_box, lane, ego, ctx
        self.steps = int(round(config.failsafe_period_s / config.dt))
        self.tracks = tracks
        self._stop_now_collides: bool | None = None

    @functools.cached_property
    def followed(self) -> np.ndarray:
        """The followed agents' rows (picked only when a plan is checked)."""
        return followed_rows(self.tracks)

    @property
    def active(self) -> bool:
        return self.steps > 0 and len(self.followed) > 0

    def plan_problem(self, states: np.ndarray, controls: np.ndarray) -> str | None:
        """None, or FAILSAFE_FAILS, for a plan at the screening step (states (S+1, 4): x, y, yaw, v;
        controls (S+1, 2): acceleration, steering)."""
        if not self.active or len(states) <= self.steps:
            return None
        x, y, yaw, v = (float(value) for value in states[self.steps])
        accel, steering = (float(value) for value in controls[self.steps])
        return self._problem(x, y, yaw, v, accel, steering)

    def trajectory_problem(self, plan: Trajectory) -> str | None:
        """The same for a hand-off (a stitched previous plan)."""
        if not self.active:
            return None
        p = plan.sample(self.steps * self.config.dt)
        return self._problem(p["x"], p["y"], p["yaw"], p["speed"], p["accel"], p["steering"])

    def _problem(self, x: float, y: float, yaw: float, speed: float, accel: float, steering: float) -> str | None:
        mark = time.perf_counter()
        try:
            wheelbase = self.fallbacks.vehicle.wheelbase
            branch = EgoState(max(speed, 0.0), accel, float(np.tan(steering)) / wheelbase, steering)
            lane = self._lane_seen_from(x, y, yaw)
            stop = self.fallbacks.stop(branch, (), urgent=True, lane=lane, dt=self.config.dt)
            if not self._collides(stop.in_map_frame(x, y, yaw), self.steps):
                return None
            if self.stop_now_collides():
                if FAILSAFE_WAIVED not in self.ctx.reasons:
                    self.ctx.reasons.append(FAILSAFE_WAIVED)
                return None
            return FAILSAFE_FAILS
        finally:
            self.ctx.stage("failsafe", mark)

    def _lane_seen_from(self, x: float, y: float, yaw: float) -> np.ndarray | None:
        """The lane (validated by the pipeline: (K, 2) finite points, or None) in the frame of the pose
        (x, y, yaw)."""
        if self.lane is None:
            return None
        d = self.lane - (x, y)
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)

    def stop_now_collides(self) -> bool:
        """Whether the emergency stop from now runs into a followed agent (computed once)."""
        if self._stop_now_collides is None:
            stop = self.fallbacks.stop(self.ego, (), urgent=True, lane=self.lane, dt=self.config.dt)
            self._stop_now_collides = self._collides(stop, 0)
        return self._stop_now_collides

    def _collides(self, stop: Trajectory, start: int) -> bool:
        """Whether a stop that starts at the tracks' sample `start` runs into a followed agent. Only the
        agents whose boxes come near the stop's within the same stretch of time (NEAR_CHUNK samples)
        are screened: the boxes between two samples lie within their hull, whatever their heading, so
        none that could touch the stop is left out. The followed agents of a highway are most of them,
        and their swept bounds over the whole hand-off cost more than the screening itself."""
        samples = self.tracks.xy.shape[1] - start
        dense = stop.dense(np.arange(samples) * self.config.dt)
        rows = self.followed
        reach = 0.5 * (np.hypot(self.tracks.length[rows], self.tracks.width[rows]) + np.hypot(*self.screen_box))
        near = np.zeros(len(rows), bool)
        for first in range(0, max(samples - 1, 1), NEAR_CHUNK):
            chunk = slice(first, min(first + NEAR_CHUNK + 1, samples))  # the chunks share their end samples
            ego = dense.xy[0, chunk]
            overlaps = np.ones(len(rows), bool)
            for axis in (0, 1):  # a coordinate at a time: numpy reduces (M, S) 20x faster than (M, S, 2) over S
                along = self.tracks.xy[rows, start + chunk.start:start + chunk.stop, axis]
                overlaps &= (along.min(1) - reach <= ego[:, axis].max()) & (along.max(1) + reach >= ego[:, axis].min())
            near |= overlaps
        if not near.any():
            return False
        return bool(screen(dense, rows_of(self.tracks, rows[near], start), *self.screen_box, 0.0).collides[0])
