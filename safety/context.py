"""The per-tick context: when the tick started, the wall time spent in each stage, and the reasons
collected on the way. One is made per SafetyLayer.plan call and handed to every step, instead of
threading timings and reasons through each call."""
from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class TickContext:
    """started: perf_counter() at the tick's start [s]; budget_s: the tick's wall-clock budget [s]
    (inf: none); timings: stage -> wall time [s] (stages that run once per refinement attempt add
    up); reasons: what the hand-off will say, in order."""

    budget_s: float = float("inf")
    started: float = field(default_factory=time.perf_counter)
    timings: dict[str, float] = field(default_factory=dict)
    reasons: list[str] = field(default_factory=list)

    def stage(self, name: str, since: float) -> float:
        """Adds the time since `since` to stage `name`; returns now, the start of the next stage."""
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - since
        return now

    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def finish(self) -> dict[str, float]:
        """The timings with the tick's total."""
        self.timings["total"] = self.elapsed()
        return self.timings
