"""The safety layer's input containers. Numpy only; ego frame at the current time (x forward, y left,
yaw counter-clockwise [rad]), SI units, times in seconds from now.

Nothing here knows about CogAD: any planner that proposes N candidate trajectories and any predictor
that forecasts agents as K modes can fill these.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from cogad.safety.comfort import LON_ACCEL_BOUNDS, MAX_LAT_ACCEL, MAX_LON_JERK


class BoxColumn(IntEnum):
    """The columns of an oriented-box array (..., 5), such as PredictedAgents.boxes."""

    X = 0  # [m]
    Y = 1  # [m]
    YAW = 2  # [rad]
    LENGTH = 3  # [m]
    WIDTH = 4  # [m]


class PoseColumn(IntEnum):
    """The columns of a pose array (..., 3), such as PredictedAgents.futures."""

    X = 0  # [m]
    Y = 1  # [m]
    YAW = 2  # [rad]


@dataclass(frozen=True)
class VehicleParams:
    """Ego geometry [m] and limits. Defaults: a mid-size car (highway-env's 5 x 2 m vehicle), with
    braking and jerk inside the nuPlan comfort bounds for normal driving."""

    length: float = 5.0
    width: float = 2.0
    wheelbase: float = 3.0
    max_speed: float = 35.0  # [m/s]
    max_accel: float = LON_ACCEL_BOUNDS[1]  # [m/s^2] nuPlan comfort bound
    max_brake: float = -LON_ACCEL_BOUNDS[0]  # [m/s^2] comfortable braking (nuPlan bound)
    emergency_brake: float = 8.0  # [m/s^2] what the fallback may use
    max_jerk: float = MAX_LON_JERK  # [m/s^3] nuPlan longitudinal jerk bound
    emergency_jerk: float = 15.0  # [m/s^3]
    max_steer: float = 0.6  # [rad]
    max_steer_rate: float = 0.8  # [rad/s]
    max_lateral_accel: float = MAX_LAT_ACCEL  # [m/s^2] nuPlan bound
    max_curvature: float = 0.2  # [1/m] (minimum turning radius 5 m)
    # [m] how far ahead of the rear axle the ego frame's origin lies. A kinematic bicycle's point there
    # moves at the slip angle beta off the heading, sin(beta) = curvature * slip_arm_m, and the layer
    # plans from that course (0: the origin is on the rear axle, whose path runs along the heading).
    # highway-env's car is such a bicycle with its length as the wheelbase, its centre the origin: 2.5
    slip_arm_m: float = 0.0

    @property
    def steering_limit(self) -> float:
        """The largest steering angle [rad] the car may use: its steering stop, or the angle of its
        minimum turning radius (max_curvature) where that binds first, as it does for the defaults
        (tan(0.6) / 3 m is 0.23 1/m, over the 0.2 1/m that verification holds a plan to)."""
        return min(self.max_steer, float(np.arctan(self.wheelbase * self.max_curvature)))

    def validate(self) -> None:
        for name, value in self.__dict__.items():
            if name == "slip_arm_m":
                if not (np.isfinite(value) and value >= 0):
                    raise ValueError(f"VehicleParams.slip_arm_m must be finite and >= 0, got {value}")
            elif not (np.isfinite(value) and value > 0):
                raise ValueError(f"VehicleParams.{name} must be finite and > 0, got {value}")

    def course_angle(self, curvature: float) -> float:
        """The angle [rad] between the heading and the way the ego frame's origin moves on a path of
        this curvature [1/m] (the slip angle; 0 where slip_arm_m is 0 or the curvature is no number:
        such an ego is refused by its own validation, in the car's frame)."""
        try:
            curvature = float(curvature)
        except (TypeError, ValueError):  # the ego's own validation reports it
            return 0.0
        if not self.slip_arm_m or not np.isfinite(curvature):
            return 0.0
        return float(np.arcsin(np.clip(curvature * self.slip_arm_m, -1.0, 1.0)))


@dataclass(frozen=True)
class EgoState:
    """The ego now. Its pose is the origin of the ego frame by definition, so only the motion is
    given: speed [m/s] (>= 0), longitudinal acceleration [m/s^2], curvature [1/m] of the current
    path, steering angle [rad] of the front wheels in the layer's own bicycle (VehicleParams: curvature
    = tan(angle) / wheelbase; a car whose steering geometry differs hands the angle that bicycle
    needs for the curvature the car drives; None when not measured: the fallback and the MPC then
    start from the steering that holds the curvature)."""

    speed: float
    accel: float = 0.0
    curvature: float = 0.0
    steering: float | None = None

    @classmethod
    def from_yaw_rate(cls, speed: float, accel: float, yaw_rate: float, steering: float | None = None) -> "EgoState":
        """From the speed [m/s] and the measured yaw rate [rad/s]: curvature = yaw rate / speed, and
        zero below 0.5 m/s, where that quotient is noise."""
        return cls(speed=speed, accel=accel, curvature=yaw_rate / speed if speed > 0.5 else 0.0, steering=steering)

    def steering_angle(self, wheelbase: float) -> float:
        """The measured steering, or where none was measured the angle that holds the curvature."""
        return float(self.steering) if self.steering is not None else float(np.arctan(wheelbase * self.curvature))

    def sanitised(self, vehicle: VehicleParams) -> tuple["EgoState", list[str]]:
        """A finite state inside the vehicle's envelope, and the reasons for each change made."""
        reasons, values = [], {}
        for name, limit in (("speed", vehicle.max_speed), ("accel", vehicle.emergency_brake),
                            ("curvature", vehicle.max_curvature), ("steering", vehicle.max_steer)):
            value = getattr(self, name)
            if value is None:  # steering not measured
                values[name] = None
                continue
            if not np.isfinite(value):
                reasons.append(f"ego_{name}_not_finite")
                value = 0.0
            low = 0.0 if name == "speed" else -limit
            clipped = float(np.clip(value, low, limit))
            if clipped != value:
                reasons.append(f"ego_{name}_clipped")
            values[name] = clipped
        return EgoState(**values), reasons


@dataclass(frozen=True)
class Candidates:
    """N proposed trajectories.

    waypoints: (N, T, 2) [m] at times dt, 2 dt, ..., T dt (not including now);
    probabilities: (N,) the planner's confidence (need not sum to one);
    intent_ids, mode_ids: (N,) int, where each candidate came from (e.g. 30 intents x 6 modes).
    """

    waypoints: np.ndarray
    probabilities: np.ndarray
    intent_ids: np.ndarray
    mode_ids: np.ndarray
    dt: float = 0.5

    def __post_init__(self):
        self.validate()

    @staticmethod
    def from_grid(trajectories: np.ndarray, intent_probs: np.ndarray, mode_probs: np.ndarray, dt: float = 0.5) -> "Candidates":
        """From an (I, M, T, 2) grid with intent probabilities (I,) and mode probabilities (I, M)
        given the intent: probability = p(intent) * p(mode | intent)."""
        i, m = trajectories.shape[:2]
        ids = np.indices((i, m)).reshape(2, -1)
        prob = (np.asarray(intent_probs, float)[:, None] * np.asarray(mode_probs, float)).reshape(-1)
        return Candidates(np.asarray(trajectories, float).reshape(i * m, *trajectories.shape[2:]), prob, ids[0], ids[1], dt)

    @property
    def count(self) -> int:
        return int(self.waypoints.shape[0]) if self.waypoints.ndim == 3 else 0

    def validate(self) -> None:
        """Raises ValueError naming the field whose shape or value the layer cannot use (cheap: shapes
        and the time step only; non-finite values are the validate step's to drop, with a reason)."""
        way = np.asarray(self.waypoints)
        if way.ndim != 3 or way.shape[-1] != 2 or way.shape[1] < 1:
            raise ValueError(f"Candidates.waypoints: expected shape (N, T >= 1, 2), got {way.shape}")
        n = way.shape[0]
        for name in ("probabilities", "intent_ids", "mode_ids"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"Candidates.{name}: expected shape ({n},), got {np.shape(getattr(self, name))}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"Candidates.dt must be finite and > 0, got {self.dt}")


@dataclass(frozen=True)
class PredictedAgents:
    """A agents with K forecast modes each.

    boxes: (A, 5) BoxColumn [x, y, yaw, length, width] now; confidence: (A,) detection confidence in [0, 1];
    classes: (A,) int (0 vehicle, 1 static obstacle, ... : the caller's labels, kept for reports);
    futures: (A, K, T, 3) PoseColumn [x, y, yaw] at times dt .. T dt; mode_probs: (A, K).
    """

    boxes: np.ndarray
    confidence: np.ndarray
    classes: np.ndarray
    futures: np.ndarray
    mode_probs: np.ndarray
    dt: float = 0.5

    def __post_init__(self):
        self.validate()

    @staticmethod
    def empty(modes: int = 6, steps: int = 6, dt: float = 0.5) -> "PredictedAgents":
        return PredictedAgents(np.zeros((0, 5)), np.zeros(0), np.zeros(0, int), np.zeros((0, modes, steps, 3)),
                               np.zeros((0, modes)), dt)

    @property
    def count(self) -> int:
        return int(self.boxes.shape[0]) if self.boxes.ndim == 2 else 0

    def validate(self) -> None:
        """Raises ValueError naming the field whose shape or value the layer cannot use (cheap: shapes
        and the time step only)."""
        boxes = np.asarray(self.boxes)
        if boxes.ndim != 2 or boxes.shape[1] != len(BoxColumn):
            raise ValueError(f"PredictedAgents.boxes: expected shape (A, {len(BoxColumn)}), got {boxes.shape}")
        a = boxes.shape[0]
        futures = np.asarray(self.futures)
        if futures.ndim != 4 or futures.shape[0] != a or futures.shape[-1] != len(PoseColumn):
            raise ValueError(f"PredictedAgents.futures: expected shape ({a}, K, T, {len(PoseColumn)}), got {futures.shape}")
        expected = {"confidence": (a,), "classes": (a,), "mode_probs": futures.shape[:2]}
        for name, shape in expected.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"PredictedAgents.{name}: expected shape {shape}, got {np.shape(getattr(self, name))}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"PredictedAgents.dt must be finite and > 0, got {self.dt}")

    def take(self, index) -> "PredictedAgents":
        """The agents at `index` (indices or a boolean mask)."""
        return PredictedAgents(self.boxes[index], self.confidence[index], self.classes[index], self.futures[index],
                               self.mode_probs[index], self.dt)


@dataclass(frozen=True)
class RoadBoundaries:
    """Road boundary polylines: points (E, P, 2) [m] with a validity mask (E,). Optional input.

    lanes: the map's directed lane centrelines, each (P_i >= 2, 2) [m], with lane_widths, one width
    [m] per lane: under the "lane" road rule the car's centre must also stay on the lane it is
    nearest by distance and heading (road.py), as a simulator that judges the road by lanes has it.
    Empty: the edges alone are the road."""

    points: np.ndarray
    mask: np.ndarray = field(default=None)
    lanes: tuple = ()
    lane_widths: tuple = ()

    def valid_points(self) -> list[np.ndarray]:
        mask = np.ones(len(self.points), bool) if self.mask is None else np.asarray(self.mask, bool)
        return [np.asarray(p, float) for p, keep in zip(self.points, mask) if keep]
