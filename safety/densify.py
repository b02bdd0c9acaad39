"""Step 2: densify candidates from the current ego state to dt samples with heading, speed,
acceleration and curvature.

A cubic spline in time per axis runs through the ego now (origin, velocity (v0, 0): the ego frame's
x axis is the heading) and through every waypoint; the far end is natural. Heading, speed and
curvature come from its derivatives; below a crawl speed the heading is held, since the direction of
a near-zero velocity is noise. within_speed_limits then retimes, along its own path, every candidate
that the car could not drive from its speed and acceleration now, so that what is screened is where
the car can be.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

from cogad.safety.geometry import along_paths, arc_length, gradient_rows, interp_rows

CRAWL_SPEED = 0.2  # [m/s]
CURVE_WINDOW_M = 5.0  # the path length over which a bend's curvature is averaged for its speed
# the share of the lateral bound a bend's speed is set to: the jerk-limited follower reaches the
# bend's speed late, and at the whole bound overshot it by 18 % (5.8 m/s^2 in a 12 m turn)
CURVE_LATERAL_SHARE = 0.85


@dataclass(frozen=True)
class DenseTrajectories:
    """N trajectories at S + 1 samples, t = 0, dt, ..., S dt (index 0 is the ego now).

    t: (S+1,) [s]; xy: (N, S+1, 2) [m]; yaw: (N, S+1) [rad]; speed: (N, S+1) [m/s];
    accel: (N, S+1) [m/s^2] along the path; jerk: (N, S+1) [m/s^3]; curvature: (N, S+1) [1/m];
    lateral_accel: (N, S+1) [m/s^2] = speed^2 * curvature.
    """

    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    jerk: np.ndarray
    curvature: np.ndarray

    @property
    def lateral_accel(self) -> np.ndarray:
        return self.speed ** 2 * self.curvature

    @property
    def count(self) -> int:
        return int(self.xy.shape[0])

    def take_samples(self, count: int) -> "DenseTrajectories":
        """The first `count` samples of every trajectory."""
        return DenseTrajectories(self.t[:count], self.xy[:, :count], self.yaw[:, :count], self.speed[:, :count],
                                 self.accel[:, :count], self.jerk[:, :count], self.curvature[:, :count])

    def take(self, index) -> "DenseTrajectories":
        return DenseTrajectories(self.t, self.xy[index], self.yaw[index], self.speed[index], self.accel[index],
                                 self.jerk[index], self.curvature[index])

    def path_length(self) -> np.ndarray:
        """(N,) [m] length travelled over the horizon."""
        step = self.xy[:, 1:] - self.xy[:, :-1]
        # sqrt of the squares as np.linalg.norm computes them, in a quarter of its time
        return np.sqrt(step[..., 0] ** 2 + step[..., 1] ** 2).sum(-1)


def headings_from_velocity(vx: np.ndarray, vy: np.ndarray, speed: np.ndarray, initial: float | np.ndarray = 0.0,
                           hold_below: float = CRAWL_SPEED) -> np.ndarray:
    """Heading (N, S) of velocities, holding the last heading (the initial one at first) while the
    speed is below hold_below (a crawl). A car that reverses keeps its heading: where the velocity
    turns by more than a right angle from one sample to the next, the heading is the velocity's
    opposite (as from the start, where the velocity points away from the initial heading), so that a
    candidate crawling back and forth does not spin its box by half a turn in a step."""
    vx = np.asarray(vx, np.float64)
    if vx.ndim != 2:
        raise ValueError(f"headings_from_velocity: velocities (N, S) expected, got shape {vx.shape}")
    # the compiled loop reads its arrays unchecked: each is made (N, S) here, or refused; and writable,
    # as densify's own call passes them (a read-only broadcast view would compile a second copy of it)
    vx, vy, speed = (np.require(np.broadcast_to(v, vx.shape), np.float64, ["C", "W"]) if np.shape(v) != vx.shape
                     else np.require(v, np.float64, ["C", "W"]) for v in (vx, vy, speed))
    initial = np.require(np.broadcast_to(np.asarray(initial, np.float64), vx.shape[:1]), np.float64, ["C", "W"])
    if vx.shape[1] == 0:
        return np.zeros(vx.shape)
    return _headings(vx, vy, speed, initial, float(hold_below))


@njit(cache=True)
def _headings(vx, vy, speed, initial, hold_below):
    """headings_from_velocity row by row, compiled (its numpy form, a hold loop over the samples, an
    unwrap and a shift, cost 0.4 ms a tick for 180 candidates): atan2 of each velocity, the heading
    before it where the speed is below hold_below, unwrapped by half turns as np.unwrap(period=pi)
    does, then shifted by the half turns that bring the start nearest the row's initial heading."""
    n, samples = vx.shape
    yaw = np.empty((n, samples))
    half, turn = 0.5 * math.pi, math.pi
    for i in range(n):
        held = initial[i]
        for k in range(samples):
            if speed[i, k] >= hold_below:
                held = math.atan2(vy[i, k], vx[i, k])
            yaw[i, k] = held
        # np.unwrap with period pi: each step taken the lesser way round modulo a half turn
        correction, before = 0.0, yaw[i, 0]
        for k in range(1, samples):
            raw = yaw[i, k]
            step = raw - before
            before = raw
            if abs(step) >= half:
                wrapped = np.fmod(step + half, turn)
                if wrapped < 0.0:
                    wrapped += turn
                wrapped -= half
                if wrapped == -half and step > 0.0:
                    wrapped = half
                correction += wrapped - step
            yaw[i, k] = raw + correction
        start = turn * np.rint((initial[i] - yaw[i, 0]) / turn)
        for k in range(samples):
            yaw[i, k] += start
    return yaw


def curvature_of(vx: np.ndarray, vy: np.ndarray, ax: np.ndarray, ay: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Signed curvature [1/m] of a motion from its velocity (vx, vy) and acceleration (ax, ay); zero
    below a crawl, where the heading itself is undefined."""
    return np.where(speed > CRAWL_SPEED, (vx * ay - vy * ax) / np.maximum(speed, CRAWL_SPEED) ** 3, 0.0)


def from_positions(t: np.ndarray, xy: np.ndarray, initial_yaw: float | np.ndarray = 0.0) -> DenseTrajectories:
    """Derive heading, speed, acceleration, jerk and curvature from sampled positions (N, S+1, 2)."""
    dt = float(t[1] - t[0])
    vel = np.gradient(xy, dt, axis=1)
    acc = np.gradient(vel, dt, axis=1)
    speed = np.linalg.norm(vel, axis=-1)
    yaw = headings_from_velocity(vel[..., 0], vel[..., 1], speed, initial_yaw)
    curvature = curvature_of(vel[..., 0], vel[..., 1], acc[..., 0], acc[..., 1], speed)
    along = np.gradient(speed, dt, axis=1)
    jerk = np.gradient(along, dt, axis=1)
    return DenseTrajectories(t, xy, yaw, speed, along, jerk, curvature)


@functools.lru_cache(maxsize=16)
def _spline_weights(t_count: int, waypoint_dt: float, steps: int, dt: float) -> np.ndarray:
    """(3 (S+1), T+2): the value, first and second derivative at t = 0, dt, ..., S dt of the cubic
    spline in time through 0 at t = 0 and T knots at waypoint_dt, 2 waypoint_dt, ..., as weights of
    those T+1 knot values and of the start velocity (the last column); the far end is natural. The
    spline of each unit input, evaluated once: any spline of the family is their weighted sum."""
    knots_t = np.concatenate([[0.0], np.arange(1, t_count + 1) * waypoint_dt])
    inputs = t_count + 2
    unit = np.eye(inputs)
    spline = CubicSpline(knots_t, unit[:, :-1].T, axis=0, bc_type=((1, unit[:, -1]), (2, np.zeros(inputs))))
    t = np.arange(steps + 1) * dt
    weights = np.concatenate([spline(t), spline(t, 1), spline(t, 2)])
    weights.setflags(write=False)
    return weights


def densify(waypoints: np.ndarray, waypoint_dt: float, speed0: float, dt: float, horizon_s: float) -> DenseTrajectories:
    """waypoints (N, T, 2) at waypoint_dt .. T waypoint_dt -> DenseTrajectories at dt up to horizon_s
    (or the waypoints' own horizon, if shorter)."""
    n, t_count, _ = waypoints.shape
    horizon = min(horizon_s, t_count * waypoint_dt)
    steps = max(int(round(horizon / dt)), 1)
    t = np.arange(steps + 1) * dt
    if n == 0:
        empty = np.zeros((0, steps + 1))
        return DenseTrajectories(t, np.zeros((0, steps + 1, 2)), empty, empty, empty, empty, empty)
    # the spline is linear in what it runs through: its values and derivatives at t are fixed
    # weights of the knots and the start velocity, computed once per timing (a spline fit per tick
    # cost a millisecond of scipy's set-up for 180 candidates)
    weights = _spline_weights(t_count, float(waypoint_dt), steps, float(dt))  # (3 (S+1), T+2)
    data = np.zeros((t_count + 2, 2, n))  # every candidate's x, then every candidate's y
    data[1:-1] = np.moveaxis(waypoints, 0, 2)
    data[-1, 0] = speed0
    # the value, velocity and acceleration of x and y, each as one contiguous (N, S+1) array (the
    # screening reads them as flat columns, and every step on a strided view costs more)
    (x, y), (vx, vy), (ax, ay) = np.ascontiguousarray(
        (weights @ data.reshape(t_count + 2, 2 * n)).reshape(3, steps + 1, 2, n).transpose(0, 2, 3, 1))
    xy = np.stack([x, y], -1)
    speed, curvature, along, jerk = _motion(vx, vy, ax, ay, float(dt), CRAWL_SPEED)
    yaw = _headings(vx, vy, speed, np.zeros(n), CRAWL_SPEED)
    return DenseTrajectories(t, xy, yaw, speed, along, jerk, curvature)


@njit(cache=True)
def _motion(vx, vy, ax, ay, dt, crawl):
    """(speed, curvature, acceleration along the path, jerk), each (N, S+1), of velocities and
    accelerations (N, S+1), in one compiled pass (the same expressions as curvature_of and
    np.gradient's, which as a dozen numpy passes cost most of densify): below a crawl the curvature
    is 0 and the acceleration along the path its magnitude, since the heading is undefined there."""
    n, samples = vx.shape
    speed, curvature, along = np.empty((n, samples)), np.empty((n, samples)), np.empty((n, samples))
    for i in range(n):
        for k in range(samples):
            v = math.hypot(vx[i, k], vy[i, k])
            speed[i, k] = v
            if v > crawl:
                curvature[i, k] = (vx[i, k] * ay[i, k] - vy[i, k] * ax[i, k]) / math.pow(v, 3.0)
                along[i, k] = (vx[i, k] * ax[i, k] + vy[i, k] * ay[i, k]) / v
            else:
                curvature[i, k] = 0.0
                along[i, k] = math.hypot(ax[i, k], ay[i, k])
    return speed, curvature, along, gradient_rows(along, dt)


def curve_speed_cap(arc: np.ndarray, yaw: np.ndarray, max_lateral_accel: float, brake: float) -> np.ndarray:
    """(N, S+1) [m/s]: the fastest speed at each sample of N paths (arc lengths arc, headings yaw
    (N, S+1)) at which the car turns within max_lateral_accel, lowered ahead of each bend so that
    braking at `brake` [m/s^2] from it reaches the bend's speed in time (a backward pass along the
    path). The curvature is the heading's change over CURVE_WINDOW_M of path about each sample: a
    spline's curvature spikes where it starts along the car's heading and bends at once onto the
    waypoints (0.25 1/m over a metre, a 4 m/s cap), which the smoother irons out anyway."""
    half, samples = 0.5 * CURVE_WINDOW_M, arc.shape[1]
    ends = np.concatenate([np.minimum(arc + half, arc[:, -1:]), np.maximum(arc - half, 0.0)], axis=1)
    headings = interp_rows(ends, arc, yaw)[0]  # the window's two ends in one search
    ahead, behind = headings[:, :samples], headings[:, samples:]
    span = np.maximum(ends[:, :samples] - ends[:, samples:], 1e-6)
    bend = np.where(span >= 0.5 * CURVE_WINDOW_M, np.abs(ahead - behind) / span, 0.0)  # too short a path: no bend
    cap = np.sqrt(max_lateral_accel / np.maximum(bend, 1e-9))
    # braking back from every later sample j: cap_k^2 = min over j >= k of cap_j^2 + 2 brake (arc_j -
    # arc_k), that is a running minimum from the far end of cap^2 + 2 brake arc, less 2 brake arc_k
    reach = cap * cap + 2 * brake * arc
    reach = np.minimum.accumulate(reach[:, ::-1], axis=1)[:, ::-1]
    return np.sqrt(np.maximum(reach - 2 * brake * arc, 0.0))


def within_speed_limits(dense: DenseTrajectories, accel0: float, max_accel: float, max_brake: float, max_jerk: float,
                        max_lateral_accel: float | None = None, tolerance_m: float = 0.3) -> DenseTrajectories:
    """The candidates retimed along their own paths to the speeds the car can reach from its speed
    and acceleration now, within max_accel, max_brake [m/s^2] and max_jerk [m/s^3]: each candidate's
    speed is tracked by a jerk-limited follower, and a candidate that the follower falls more than
    tolerance_m behind or ahead of follows its path at the follower's speed (and runs on straight
    along its last heading past the path's end, where braking could not stop it in time). The others
    are returned as they are.

    A learned planner's candidate need not be one the car can drive: a network without ego state
    plans at the speed a scene usually has, 80 m in 3 s from a crawl. Screened as planned, such a
    candidate passes where the car will never be, and its refinement, which keeps the limits, then
    collides elsewhere; screened as the car can drive it, the verdict is the one refinement meets.

    With max_lateral_accel [m/s^2], the follower also slows for each bend of the path to a speed
    that turns within it (curve_speed_cap at CURVE_LATERAL_SHARE of it, braking into it at half
    max_brake, which leaves room for the jerk limit's ramp): a lane keeper's 10 m/s through a
    junction's 12 m turn asks 8 m/s^2, and the smoother, held to the limit, then widened the turn
    by 1.5 m into the oncoming lane."""
    n, s1 = dense.xy.shape[:2]
    if n == 0 or s1 < 2:
        return dense
    dt = float(dense.t[1] - dense.t[0])
    arc = arc_length(dense.xy)
    wanted = np.ascontiguousarray(dense.speed.T, np.float64)  # (S+1, N): one contiguous row per step
    bends = np.zeros(0, int)
    if max_lateral_accel is not None:
        bound = CURVE_LATERAL_SHARE * max_lateral_accel
        # a bend's curvature, averaged over a window, is at most the path's largest: a row whose top
        # speed turns within the bound at that curvature cannot meet its cap anywhere
        maybe = np.flatnonzero(dense.speed.max(axis=1) ** 2 * np.abs(dense.curvature).max(axis=1) > bound)
        cap = curve_speed_cap(arc[maybe], dense.yaw[maybe], bound, 0.5 * max_brake)
        binds = (dense.speed[maybe] > cap + 1e-6).any(axis=1)  # the rows whose own timing turns too hard
        bends, cap = maybe[binds], cap[binds]
        bend_arc = arc[bends]
    accel0 = min(max(float(accel0), -max_brake), max_accel)
    if len(bends):
        # each bending row's arc lengths shifted past the row before's, laid end to end (the follower
        # looks up the cap where the car is about to be in its own row's stretch of them)
        last = bend_arc[:, -1]
        shift = np.arange(len(bends)) * (float(last.max()) + 2.0)
        keys, flat_arc, flat_cap = (bend_arc + shift[:, None]).ravel(), bend_arc.ravel(), cap.ravel()
    else:
        last = shift = keys = flat_arc = flat_cap = np.zeros(0)
    speed, accel = _follow(wanted, accel0, float(max_accel), float(max_brake), float(max_jerk), dt,
                           bends.astype(np.int64), np.ascontiguousarray(keys), np.ascontiguousarray(flat_arc),
                           np.ascontiguousarray(flat_cap), shift, np.ascontiguousarray(last))
    speed, accel = speed.T, accel.T
    travelled = np.concatenate([np.zeros((n, 1)), np.cumsum(0.5 * (speed[:, 1:] + speed[:, :-1]) * dt, axis=1)], 1)
    retime = np.flatnonzero(np.abs(travelled - arc).max(axis=1) > tolerance_m)
    if len(retime) == 0:
        return dense
    r = retime
    moved, heading, past, (bend,) = along_paths(travelled[r], arc[r], dense.xy[r], dense.yaw[r], dense.curvature[r])
    xy, yaw, curvature = dense.xy.copy(), dense.yaw.copy(), dense.curvature.copy()
    v, along, jerk = dense.speed.copy(), dense.accel.copy(), dense.jerk.copy()
    xy[r], yaw[r] = moved, heading
    curvature[r] = np.where(past, 0.0, bend)
    v[r], along[r] = speed[r], accel[r]
    jerk[r] = gradient_rows(np.ascontiguousarray(accel[r]), dt)
    return DenseTrajectories(dense.t, xy, yaw, v, along, jerk, curvature)


@njit(cache=True)
def _follow(wanted, accel0, max_accel, max_brake, max_jerk, dt, bends, keys, flat_arc, flat_cap, shift, last):
    """within_speed_limits' jerk-limited follower, step by step (a loop of 30-50 steps over a few
    hundred rows, compiled: in numpy its cost was the per-call overhead of each step's twenty array
    operations). wanted (S+1, N): the speeds wanted, lowered in place where a bend caps them;
    bends (B,): the rows with a cap, whose arc lengths (shifted past the row before's), own arc
    lengths and caps lie in keys, flat_arc, flat_cap (B (S+1),), shift (B,) and last (B,) their
    shifts and path lengths. Returns (speed, accel), each (S+1, N)."""
    s1, n = wanted.shape
    speed, accel = np.empty_like(wanted), np.empty_like(wanted)
    speed[0] = wanted[0]
    accel[0] = accel0
    jerk_step = max_jerk * dt
    at = np.zeros(bends.shape[0])  # the bending rows' arc length reached so far
    for k in range(1, s1):
        for i in range(bends.shape[0]):
            b = bends[i]
            before = speed[k - 1, b]
            # the cap where the car is about to be (past the path's end it runs on straight: no cap)
            ahead = at[i] + before * dt
            row = i * s1
            after = row + np.searchsorted(keys[row:row + s1], min(ahead, last[i] + 1.0) + shift[i], side="right")
            after = min(max(after, row + 1), row + s1 - 1)
            lo_arc, hi_arc = flat_arc[after - 1], flat_arc[after]
            w = (ahead - lo_arc) / max(hi_arc - lo_arc, 1e-12) if hi_arc > lo_arc else 0.0
            lo_cap = flat_cap[after - 1]
            limit = lo_cap + (flat_cap[after] - lo_cap) * w
            wanted[k, b] = min(wanted[k, b], limit if ahead < last[i] else np.inf)
        for j in range(n):
            gap = wanted[k, j] - speed[k - 1, j]
            # the acceleration that closes the gap in one step, no larger than one that can still
            # ramp to zero at the jerk limit before the speed overshoots, then within the jerk limit
            # of the last one and within the limits
            reach = math.sqrt(2 * max_jerk * abs(gap))
            a = min(max(gap / dt, -reach), reach)
            a = min(max(a, max(accel[k - 1, j] - jerk_step, -max_brake)), min(accel[k - 1, j] + jerk_step, max_accel))
            accel[k, j] = a
            speed[k, j] = max(speed[k - 1, j] + 0.5 * dt * (accel[k - 1, j] + a), 0.0)
        for i in range(bends.shape[0]):
            at[i] = at[i] + 0.5 * (speed[k - 1, bends[i]] + speed[k, bends[i]]) * dt
    return speed, accel


def warm_up() -> None:
    """Compile (or load from the cache) densify's and geometry's loops, on a candidate that is retimed
    and slowed for a bend, so that a tick does not pay for them (a tick that retimes nothing would
    leave the interpolation to the first one that does)."""
    t = np.arange(1, 7) * 0.5
    bend = np.stack([20.0 * t, 0.4 * (20.0 * t) ** 2 / 10.0], -1)[None]
    within_speed_limits(densify(bend, 0.5, 2.0, 0.1, 3.0), 0.0, 2.0, 4.0, 4.0, 3.0)
    headings_from_velocity(np.ones((1, 2)), np.zeros((1, 2)), np.ones((1, 2)))
