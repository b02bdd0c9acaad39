"""Per-episode closed-loop scores (docs/metrics.md): CARLA's and Bench2Drive's driving score and
success, efficiency against the traffic, nuPlan's whole-episode comfort verdict beside this project's
share of comfortable 20-frame windows, time-to-collision violations."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scipy.signal import savgol_filter

from cogad.safety.comfort import (LON_ACCEL_BOUNDS, MAX_JERK, MAX_LAT_ACCEL, MAX_LON_JERK, MAX_YAW_ACCEL, MAX_YAW_RATE,
                                  within_comfort_bounds)

VEHICLE_PENALTY = 0.6  # Bench2Drive, collision with a vehicle
COMFORT_WINDOW = 20
TTC_THRESHOLD_S = 1.5
DT = 0.1


@dataclass
class EpisodeTrace:
    """Filled tick by tick: ego pose and speed (right-handed world), traffic speed, time to collision."""

    x: list
    y: list
    yaw: list
    speed: list
    traffic_speed: list
    ttc_s: list

    @classmethod
    def empty(cls) -> "EpisodeTrace":
        return cls([], [], [], [], [], [])


# nuplan-devkit's Savitzky-Golay settings: accelerations smoothed over 8 frames, derivatives (jerk,
# yaw rate, yaw acceleration) over 15, polynomial order 2 (3 for the yaw acceleration)
NUPLAN_ACCEL_WINDOW, NUPLAN_DERIVATIVE_WINDOW = 8, 15


def _savgol(values: np.ndarray, window: int, order: int, deriv: int = 0, dt: float = DT) -> np.ndarray:
    window = min(window, len(values))
    return savgol_filter(values, window_length=window, polyorder=min(order, window - 1), deriv=deriv, delta=dt)


def nuplan_comfortable(speed: np.ndarray, yaw: np.ndarray, dt: float = DT) -> bool:
    """nuPlan's ego_is_comfortable verdict over a whole episode: every filtered signal strictly
    within its bound at every frame (longitudinal and lateral acceleration, the jerk's magnitude
    and its longitudinal part, yaw rate and yaw acceleration). highway-env reports no acceleration,
    so the longitudinal one is the filtered derivative of the speed (nuPlan reads the measured one)."""
    speed, yaw = np.asarray(speed, float), np.unwrap(np.asarray(yaw, float))
    if len(speed) < 4:
        return False
    yaw_rate = _savgol(yaw, NUPLAN_DERIVATIVE_WINDOW, 2, 1, dt)
    yaw_accel = _savgol(yaw, NUPLAN_DERIVATIVE_WINDOW, 3, 2, dt)
    lon = _savgol(_savgol(speed, NUPLAN_DERIVATIVE_WINDOW, 2, 1, dt), NUPLAN_ACCEL_WINDOW, 2)
    lat = _savgol(speed * yaw_rate, NUPLAN_ACCEL_WINDOW, 2)
    lon_jerk = _savgol(lon, NUPLAN_DERIVATIVE_WINDOW, 2, 1, dt)
    jerk = _savgol(np.hypot(lon, lat), NUPLAN_DERIVATIVE_WINDOW, 2, 1, dt)
    return bool(np.all((lon > LON_ACCEL_BOUNDS[0]) & (lon < LON_ACCEL_BOUNDS[1])) and np.all(np.abs(lat) < MAX_LAT_ACCEL)
                and np.all(np.abs(jerk) < MAX_JERK) and np.all(np.abs(lon_jerk) < MAX_LON_JERK)
                and np.all(np.abs(yaw_rate) < MAX_YAW_RATE) and np.all(np.abs(yaw_accel) < MAX_YAW_ACCEL))


def comfort_share(speed: np.ndarray, yaw: np.ndarray, dt: float = DT, window: int = COMFORT_WINDOW) -> float:
    """Share of `window`-frame windows whose every frame is within the nuPlan comfort bounds
    (longitudinal acceleration and jerk from the speed, lateral acceleration, yaw rate and yaw
    acceleration from the heading)."""
    if len(speed) < window:
        return float("nan")
    yaw = np.unwrap(yaw)
    accel = np.gradient(speed, dt)
    jerk = np.gradient(accel, dt)
    yaw_rate = np.gradient(yaw, dt)
    yaw_accel = np.gradient(yaw_rate, dt)
    ok = within_comfort_bounds(accel, jerk, speed * yaw_rate, yaw_rate, yaw_accel)
    windows = np.lib.stride_tricks.sliding_window_view(ok, window).all(-1)
    return float(windows.mean())


def episode_scores(trace: EpisodeTrace, collided: bool, off_road: bool, reference_distance_m: float | None) -> dict:
    x, y = np.asarray(trace.x), np.asarray(trace.y)
    travelled = float(np.hypot(np.diff(x), np.diff(y)).sum()) if len(x) > 1 else 0.0
    # without a reference (the expert, which defines the route length) the episode is its own reference
    reference = reference_distance_m if reference_distance_m else max(travelled, 1e-6)
    completion = min(1.0, travelled / reference)
    # CARLA's and Bench2Drive's: leaving the road is no infraction there, it ends the route (as a route
    # deviation does) and so costs completion; it is reported on its own as off_road
    penalty = VEHICLE_PENALTY if collided else 1.0
    speed = np.asarray(trace.speed)
    traffic = np.asarray([v for v in trace.traffic_speed if np.isfinite(v)])
    ttc = np.asarray(trace.ttc_s)
    return {
        "collision": bool(collided), "off_road": bool(off_road), "travelled_m": travelled,
        "route_completion": completion,
        "driving_score": 100.0 * completion * penalty,
        "success": bool(completion >= 0.99 and not collided and not off_road),
        "efficiency": 100.0 * float(speed.mean()) / float(traffic.mean()) if len(traffic) and traffic.mean() > 0.1 else float("nan"),
        "comfort": comfort_share(speed, np.asarray(trace.yaw)),
        "nuplan_comfortable": nuplan_comfortable(speed, np.asarray(trace.yaw)),
        "ttc_violation_share": float((ttc < TTC_THRESHOLD_S).mean()) if len(ttc) else 0.0,
        "mean_speed": float(speed.mean()) if len(speed) else 0.0,
    }
