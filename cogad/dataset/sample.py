"""The training sample: what one keyframe holds, in the ego frame of that keyframe."""
from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum

import numpy as np

from cogad.sim.commands import ROUTE_POINT_DISTANCES_M


class PoseColumn(IntEnum):
    """The columns of a pose array (..., 3): ego_future and agent_future."""

    X = 0  # [m]
    Y = 1  # [m]
    YAW = 2  # [rad]


class EgoStateColumn(IntEnum):
    """The columns of a sample's `ego_state` (3,) array."""

    SPEED = 0  # [m/s]
    ACCEL = 1  # [m/s^2]
    YAW_RATE = 2  # [rad/s]


@dataclass(frozen=True)
class SampleLayout:
    """Sizes of the padded per-sample arrays.

    future_steps at future_dt_s (6 x 0.5 s = 3 s, the paper's horizon); max_agents agents and
    max_map_elements map polylines of points_per_element points each, padded with masks.
    """

    future_steps: int = 6
    future_dt_s: float = 0.5
    max_agents: int = 48
    max_map_elements: int = 48
    points_per_element: int = 20

    def validate(self) -> None:
        for name in ("future_steps", "max_agents", "max_map_elements", "points_per_element"):
            if getattr(self, name) < 1:
                raise ValueError(f"SampleLayout.{name} must be >= 1, got {getattr(self, name)}")
        if abs(self.future_dt_s * 10 - round(self.future_dt_s * 10)) > 1e-6 or self.future_dt_s <= 0:
            raise ValueError(f"SampleLayout.future_dt_s must be a positive multiple of 0.1 s, got {self.future_dt_s}")


@dataclass(frozen=True)
class DrivingSample:
    """One keyframe. Frame: ego at the keyframe, x forward, y left, yaw CCW [rad]; SI units.

    raster: (C, H, W) bool, BEV channels as BevSpec.channel_names.
    command: () int8 cogad.sim.commands.Command.
    route_points: (K, 2) float32 [m] the route's lane centre at cogad.sim.commands.ROUTE_POINT_DISTANCES_M
        ahead, as the closed loop hands them over (read by a network only with the route-points option).
    ego_future: (T, 3) float32 [x m, y m, yaw rad] at future_dt_s steps; ego_future_mask: (T,) bool.
    ego_state: (3,) float32 [speed m/s, acceleration m/s^2, yaw rate rad/s], backward differences over the
        last 0.1 s (causal, as the closed loop measures them); the network reads them only with the
        ego-motion (CAN-bus) option, never in the paper's setting; the safety layer and the metrics
        always do.
    agents: (A, 7) float32 cogad.perception.columns.AgentColumn [x m, y m, yaw rad, length m, width m, speed m/s, class],
        every agent within keyframes.NEARBY_RADIUS_M (200 m) at t0: those inside the BEV first, then
        the others, each group nearest first. agents_nearby_mask: (A,) bool, the rows that hold one
        (what the open-loop collision metric checks); agents_mask: (A,) bool, the agents inside the
        BEV at t0 (what perception is trained and scored on), a prefix of those.
    agent_future: (A, T, 3) float32 [x m, y m, yaw rad]; agent_future_mask: (A, T) bool.
    map_points: (M, P, 2) float32 [m]; map_classes: (M,) int8 MapClass; map_mask: (M,) bool.
    scene: () int8 index into SCENES; seed: () int64; time_s: () float32 time of the keyframe.
    """

    raster: np.ndarray
    command: np.ndarray
    route_points: np.ndarray
    ego_future: np.ndarray
    ego_future_mask: np.ndarray
    ego_state: np.ndarray
    agents: np.ndarray
    agents_mask: np.ndarray
    agents_nearby_mask: np.ndarray
    agent_future: np.ndarray
    agent_future_mask: np.ndarray
    map_points: np.ndarray
    map_classes: np.ndarray
    map_mask: np.ndarray
    scene: np.ndarray
    seed: np.ndarray
    time_s: np.ndarray

    def validate(self) -> None:
        t = self.ego_future.shape[0]
        a = self.agents.shape[0]
        m = self.map_points.shape[0]
        expected = {
            "ego_future": (t, 3), "ego_future_mask": (t,), "ego_state": (3,), "agents": (a, 7),
            "agents_mask": (a,), "agents_nearby_mask": (a,), "agent_future": (a, t, 3), "agent_future_mask": (a, t),
            "map_classes": (m,), "map_mask": (m,), "command": (), "route_points": (len(ROUTE_POINT_DISTANCES_M), 2),
            "scene": (), "seed": (), "time_s": (),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"DrivingSample.{name}: expected shape {shape}, got {getattr(self, name).shape}")
        if (self.agents_mask & ~self.agents_nearby_mask).any():
            raise ValueError("DrivingSample.agents_mask must be a subset of agents_nearby_mask")
        if self.raster.ndim != 3 or self.raster.dtype != np.bool_:
            raise ValueError(f"DrivingSample.raster must be (C, H, W) bool, got {self.raster.shape} {self.raster.dtype}")
        for name in ("route_points", "ego_future", "ego_state", "agents", "agent_future", "map_points"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"DrivingSample.{name} has non-finite values")


SAMPLE_FIELDS = tuple(f.name for f in fields(DrivingSample))
