"""Step 8: the hand-off to a controller: a dense trajectory with its status, verdicts and timings,
its assembly from a refined plan, mappings to Autoware and Apollo fields, JSON export, and a
tick-by-tick feed."""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import NamedTuple

import numpy as np

from cogad.safety.densify import DenseTrajectories
from cogad.safety.geometry import arc_length
from cogad.safety.refine import RefinedPlan


class PlanStatus(str, Enum):
    REFINED_NOMINAL = "refined_nominal"  # the best-scored candidate, refined and verified
    OTHER_CANDIDATE = "other_candidate"  # a lower-ranked candidate, refined and verified
    PREVIOUS_PLAN = "previous_plan"  # the last verified plan, stitched into this tick and verified again
    FALLBACK = "fallback"  # minimal-risk stop, along the lane when one is given, else the current path


POINT_FIELDS = ("t", "x", "y", "yaw", "speed", "accel", "jerk", "curvature", "steering")


class CandidateVerdict(NamedTuple):
    """What the layer concluded about one input candidate (JSON-ready plain values). A named tuple
    rather than a frozen dataclass: a tick makes one per candidate, hundreds of them, and a frozen
    dataclass's construction cost ten times as much (1.3 ms a tick of the stack's 200 candidates)."""

    index: int
    intent: int
    mode: int
    probability: float
    verdict: str  # "selected", "passed", "collision", "off_road", "dropped:<reason>", "refine_failed:<why>"
    score: float = 0.0
    first_collision_s: float = float("inf")
    hit_agent: int = -1
    risk: float = 0.0
    min_clearance_m: float = float("inf")
    twin_of: int = -1  # a lane twin (cogad.safety.lane_twins): the index of the candidate it came from


@dataclass(frozen=True)
class Trajectory:
    """The hand-off: arrays (P,) at the controller rate, ego frame at planning time.

    t [s] from now; x, y [m]; yaw [rad]; speed [m/s]; accel [m/s^2]; jerk [m/s^3]; curvature [1/m];
    steering [rad] front wheel angle. status and reasons say what this is and why; verdicts hold one
    entry per input candidate; timings_s the wall time of each stage; emergency: a stop under the
    emergency limits (Apollo's is_estop)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    jerk: np.ndarray
    curvature: np.ndarray
    steering: np.ndarray
    status: PlanStatus
    reasons: tuple[str, ...] = ()
    selected: int = -1  # index of the input candidate followed (-1 for the fallback and a previous plan)
    verdicts: tuple[CandidateVerdict, ...] = ()
    timings_s: dict[str, float] = field(default_factory=dict)
    age_s: float = 0.0  # how long ago the plan was made (> 0 only for a stitched previous plan)
    emergency: bool = False

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def is_fallback(self) -> bool:
        return self.status == PlanStatus.FALLBACK

    def validate(self) -> None:
        """Raises ValueError when the point arrays are not one-dimensional, of one length, with t
        starting at 0 and increasing."""
        n = len(self.t)
        for name in POINT_FIELDS:
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"Trajectory.{name}: expected shape ({n},), got {np.shape(getattr(self, name))}")
        if n == 0 or abs(float(self.t[0])) > 1e-9 or (n > 1 and not np.all(np.diff(self.t) > 0)):
            raise ValueError("Trajectory.t must start at 0 and increase")

    def is_finite(self) -> bool:
        return all(np.isfinite(getattr(self, f)).all() for f in POINT_FIELDS)

    def sample(self, time_s: float) -> dict[str, float]:
        """The point at time_s [s] (linear interpolation, clamped to the ends; yaw unwrapped)."""
        t = float(np.clip(time_s, self.t[0], self.t[-1]))
        return {f: float(np.interp(t, self.t, getattr(self, f))) for f in POINT_FIELDS}

    def dense(self, t: np.ndarray) -> DenseTrajectories:
        """This trajectory at times t (within its duration; yaw unwrapped) as a batch of one, the form
        screening, the road check and the comfort scores take."""
        def at(name):
            return np.interp(t, self.t, getattr(self, name))[None]
        xy = np.stack([at("x")[0], at("y")[0]], -1)[None]
        yaw = np.interp(t, self.t, np.unwrap(self.yaw))[None]
        return DenseTrajectories(t, xy, yaw, at("speed"), at("accel"), at("jerk"), at("curvature"))

    def moved(self, x: float, y: float, yaw: float, elapsed_s: float) -> "Trajectory":
        """This trajectory seen from a later tick: the ego now stands at (x, y, yaw) of this
        trajectory's frame, elapsed_s after it was planned. Points before now are dropped, t starts at
        0 again, and age_s grows by elapsed_s. (Stitching, as Apollo's planner does across cycles.)"""
        t = self.t[self.t >= elapsed_s - 1e-9]
        if len(t) == 0 or t[0] > elapsed_s + 1e-9:
            t = np.r_[elapsed_s, t]
        values = {f: np.interp(t, self.t, getattr(self, f)) for f in POINT_FIELDS if f not in ("t", "yaw")}
        plan_yaw = np.interp(t, self.t, np.unwrap(self.yaw))
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = values.pop("x") - x, values.pop("y") - y
        return Trajectory(t - elapsed_s, c * dx + s * dy, -s * dx + c * dy, plan_yaw - yaw, status=self.status,
                          reasons=self.reasons, selected=self.selected, verdicts=(), timings_s={},
                          age_s=self.age_s + elapsed_s, emergency=self.emergency, **values)

    def rotated(self, angle: float) -> "Trajectory":
        """This trajectory in a frame turned by -angle [rad] about the origin (its points and
        headings turned by +angle); everything else is the same."""
        c, s = np.cos(angle), np.sin(angle)
        return replace(self, x=c * self.x - s * self.y, y=s * self.x + c * self.y, yaw=self.yaw + angle)

    def feed(self, controller_dt: float | None = None):
        """Iterate the points a controller polls, one per tick of controller_dt (default: the
        trajectory's own rate)."""
        dt = controller_dt or float(self.t[1] - self.t[0])
        for k in range(int(np.floor(self.duration / dt + 1e-9)) + 1):
            yield self.sample(k * dt)

    def in_map_frame(self, x: float, y: float, yaw: float) -> "Trajectory":
        """This trajectory in the map frame, for an ego that stood at (x, y, yaw) [m, rad] of the map
        when it was planned (the ego frame's origin and x axis)."""
        c, s = np.cos(yaw), np.sin(yaw)
        values = {f: getattr(self, f) for f in POINT_FIELDS}
        values["x"], values["y"] = x + c * self.x - s * self.y, y + s * self.x + c * self.y
        values["yaw"] = self.yaw + yaw
        return replace(self, **values)

    def to_autoware(self, frame_id: str = "base_link", stamp_s: float = 0.0) -> dict:
        """autoware_planning_msgs/msg/Trajectory as a dict: a std_msgs/Header (frame_id, stamp as
        builtin_interfaces/Time) and TrajectoryPoints (time_from_start as a Duration, pose with a
        yaw quaternion). frame_id names the frame the points are in: "base_link" for this ego-frame
        trajectory, "map" after in_map_frame()."""
        points = []
        for k in range(len(self.t)):
            half = 0.5 * float(self.yaw[k])
            points.append({
                "time_from_start": ros_time(float(self.t[k])),
                "pose": {"position": {"x": float(self.x[k]), "y": float(self.y[k]), "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(half)), "w": float(np.cos(half))}},
                "longitudinal_velocity_mps": float(self.speed[k]),
                "lateral_velocity_mps": 0.0,
                "acceleration_mps2": float(self.accel[k]),
                "heading_rate_rps": float(self.speed[k] * self.curvature[k]),
                "front_wheel_angle_rad": float(self.steering[k]),
                "rear_wheel_angle_rad": 0.0,
            })
        return {"header": {"stamp": ros_time(stamp_s), "frame_id": frame_id}, "points": points}

    def to_apollo(self, stamp_s: float = 0.0, sequence_num: int = 0) -> dict:
        """apollo.planning.ADCTrajectory as a dict: header, total_path_length and total_path_time,
        trajectory_point (path_point with s, kappa and dkappa; v, a, da (jerk), relative_time, steer),
        estop (is_estop on an emergency stop), gear, and trajectory_type: SPEED_FALLBACK for the
        stop, PATH_REUSED for a stitched previous plan, NORMAL otherwise. Apollo's points are in the
        frame the trajectory is in (the map frame after in_map_frame())."""
        s = arc_length(np.stack([self.x, self.y], -1))
        # dkappa over the arc length where the car moves; a standing car keeps the last value
        moving = np.r_[True, np.diff(s) > 1e-6]
        dkappa = np.zeros_like(s)
        if moving.sum() > 1:  # each point takes the value of the last point where the car moved
            dkappa = np.gradient(self.curvature[moving], s[moving], edge_order=1)[np.cumsum(moving) - 1]
        points = [{"path_point": {"x": float(self.x[k]), "y": float(self.y[k]), "theta": float(self.yaw[k]),
                                  "kappa": float(self.curvature[k]), "s": float(s[k]), "dkappa": float(dkappa[k])},
                   "v": float(self.speed[k]), "a": float(self.accel[k]), "da": float(self.jerk[k]),
                   "relative_time": float(self.t[k]), "steer": float(self.steering[k])} for k in range(len(self.t))]
        kind = ("SPEED_FALLBACK" if self.is_fallback else "PATH_REUSED" if self.status == PlanStatus.PREVIOUS_PLAN
                else "NORMAL")
        return {"header": {"timestamp_sec": float(stamp_s), "module_name": "cogad.safety", "sequence_num": int(sequence_num)},
                "total_path_length": float(s[-1]) if len(s) else 0.0, "total_path_time": self.duration,
                "trajectory_point": points, "estop": {"is_estop": self.emergency, "reason": ";".join(self.reasons)},
                "gear": "GEAR_DRIVE", "trajectory_type": kind}

    def to_json(self) -> str:
        def clean(v):
            return None if isinstance(v, float) and not np.isfinite(v) else v
        body = {f: [float(v) for v in getattr(self, f)] for f in POINT_FIELDS}
        body.update(status=self.status.value, reasons=list(self.reasons), selected=self.selected,
                    timings_s=self.timings_s, age_s=self.age_s, emergency=self.emergency,
                    verdicts=[{k: clean(v) for k, v in vd._asdict().items()} for vd in self.verdicts])
        return json.dumps(body)


def ros_time(seconds: float) -> dict:
    """builtin_interfaces/Duration (and Time): whole seconds and nanoseconds, as a dict of the
    message's fields."""
    sec = int(np.floor(seconds))
    return {"sec": sec, "nanosec": int(round((seconds - sec) * 1e9)) % 1_000_000_000}


def handoff_from_plan(plan: RefinedPlan, status: PlanStatus, reasons: tuple[str, ...], selected: int,
                      verdicts: tuple[CandidateVerdict, ...], timings: dict, plan_dt: float, handoff_dt: float,
                      handoff_horizon_s: float, wheelbase: float) -> Trajectory:
    """A refined plan (at plan_dt) resampled to the controller's rate
    handoff_dt up to handoff_horizon_s."""
    t = np.arange(int(round(handoff_horizon_s / handoff_dt)) + 1) * handoff_dt
    t = t[t <= plan.t[-1] + 1e-9]
    x, y = (np.interp(t, plan.t, plan.states[:, k]) for k in (0, 1))
    yaw = np.interp(t, plan.t, np.unwrap(plan.states[:, 2]))
    speed = np.interp(t, plan.t, plan.states[:, 3])
    # controls hold over each MPC step (zero-order hold), as the model integrated them
    index = np.minimum(np.floor(t / plan_dt + 1e-9).astype(int), len(plan.controls) - 1)
    accel, steer = plan.controls[index, 0], plan.controls[index, 1]
    jerk = np.gradient(accel, handoff_dt)
    curvature = np.tan(steer) / wheelbase
    return Trajectory(t, x, y, yaw, speed, accel, jerk, curvature, steer, status, reasons, selected, verdicts, timings)
