"""What every solver adapter returns: a status, the solution, and how long it took. No None, no raise."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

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
class SolverResult:
    """status; solution: named arrays (empty unless usable); reason: why it failed or how; time_s: wall time;
    iterations: the solver's count (0 where it has none)."""

    solver: str
    status: SolverStatus
    solution: dict[str, np.ndarray] = field(default_factory=dict)
    reason: str = ""
    time_s: float = 0.0
    iterations: int = 0

    @property
    def ok(self) -> bool:
        return self.status.usable
