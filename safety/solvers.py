"""What every solver adapter returns: a status, a typed solution, why, and how long it took. No None
return and no exception escapes an adapter."""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Generic, TypeVar

import numpy as np


class SolverStatus(str, Enum):
    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    INFEASIBLE = "infeasible"
    MAX_ITERATIONS = "max_iterations"
    FAILED = "failed"

    @property
    def usable(self) -> bool:
        return self in (SolverStatus.SOLVED, SolverStatus.SOLVED_INACCURATE)


@dataclass(frozen=True)
class SmoothedPath:
    """The smoothing QP's solution: xy (S, 2) [m] positions at dt, 2 dt, ..., S dt (not now)."""

    xy: np.ndarray


@dataclass(frozen=True)
class SpeedProfile:
    """A ruckig profile along the arc length, at t = 0, dt, ...: t [s], s [m], v [m/s], a [m/s^2],
    jerk [m/s^3], all (K,); reach_s [s]: when the target speed is reached (held after that)."""

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    reach_s: float


@dataclass(frozen=True)
class MpcSolution:
    """The bicycle MPC's solution: states (S+1, 4) [x, y, yaw, v] from now, controls (S, 2)
    [acceleration m/s^2, steering rad]."""

    states: np.ndarray
    controls: np.ndarray


Solution = TypeVar("Solution")


@dataclass(frozen=True)
class SolverResult(Generic[Solution]):
    """status; solution: the typed solution (None unless usable); reason: why it failed or how;
    time_s: wall time; iterations: the solver's count (0 where it has none)."""

    solver: str
    status: SolverStatus
    solution: Solution | None = None
    reason: str = ""
    time_s: float = 0.0
    iterations: int = 0

    @property
    def ok(self) -> bool:
        return self.status.usable and self.solution is not None
