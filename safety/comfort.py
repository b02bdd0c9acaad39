"""nuPlan's comfort bounds, in one place for the scorer, the vehicle's default limits, the
controller and the closed-loop metrics (nuplan-devkit's ego_is_comfortable thresholds)."""
from __future__ import annotations

import numpy as np

LON_ACCEL_BOUNDS = (-4.05, 2.40)  # [m/s^2] longitudinal acceleration, min and max
MAX_LAT_ACCEL = 4.89  # [m/s^2] |lateral acceleration|
MAX_JERK = 8.37  # [m/s^3] |jerk| (the whole vector)
MAX_LON_JERK = 4.13  # [m/s^3] |longitudinal jerk|
MAX_YAW_RATE = 0.95  # [rad/s]
MAX_YAW_ACCEL = 1.93  # [rad/s^2]


def within_comfort_bounds(accel: np.ndarray, jerk: np.ndarray, lateral_accel: np.ndarray, yaw_rate: np.ndarray,
                          yaw_accel: np.ndarray | None = None) -> np.ndarray:
    """Elementwise: longitudinal acceleration and jerk, lateral acceleration, yaw rate (and, where
    given, yaw acceleration) within the nuPlan comfort bounds."""
    ok = ((accel >= LON_ACCEL_BOUNDS[0]) & (accel <= LON_ACCEL_BOUNDS[1]) & (np.abs(lateral_accel) <= MAX_LAT_ACCEL)
          & (np.abs(jerk) <= MAX_LON_JERK) & (np.abs(yaw_rate) <= MAX_YAW_RATE))
    return ok if yaw_accel is None else ok & (np.abs(yaw_accel) <= MAX_YAW_ACCEL)
