"""The safety layer's settings, one frozen dataclass beside the code it configures."""
from __future__ import annotations

from dataclasses import dataclass, fields

ROAD_RULES = ("footprint", "centre", "lane")  # SafetyConfig.road_check; road.py implements each
# The layer's budget behind a learned planner in a 10 Hz loop: the 100 ms tick less the network's p99
# (20-30 ms on 2 cores), the conversion of its output into the layer's inputs (~5 ms) and what one
# refinement attempt can run past its estimate (~10 ms: the budget stops attempts from starting, not
# one under way). Measured by `cogad bench stack`: at 70 ms the slowest ticks, each one that ran out
# of budget, took 100-108 ms.
REAL_TIME_BUDGET_S = 0.06


@dataclass(frozen=True)
class ScoreWeights:
    """Soft-score weights (PDM-Closed's 5 progress : 5 TTC : 2 comfort, plus the planner's own belief).

    The score of a candidate = hard gates (no collision, on road) x weighted mean of the soft terms,
    each in [0, 1]: probability (relative to the most likely candidate), progress (path length
    relative to the longest gated one), clearance (minimum distance to agents, as
    SafetyConfig.clearance_horizon_s measures it, over the comfortable_clearance_m), comfort (share
    of samples within the comfort bounds) and route adherence (how near the route lane's centre line
    it stays, when the lane is given)."""

    probability: float = 4.0
    progress: float = 5.0
    clearance: float = 5.0
    comfort: float = 2.0
    route: float = 5.0  # adherence to the route lane, when it is given (as much as progress along it)


@dataclass(frozen=True)
class SafetyConfig:
    """dt: screening and refinement step [s]; horizon_s: planned horizon; handoff_dt / handoff_horizon_s:
    the controller's sampling and the minimum length of the hand-off (Autoware wants >= 5 s).
    margins inflate the ego box; agent modes below min_mode_prob and agents below min_confidence are
    not screened. near_distance_m: pairs closer than this get an exact FCL distance for the clearance.
    clearance_horizon_s: the score's clearance term (ScoreWeights) looks at every screened mode over
    the first this many seconds of each candidate, and over all of it at each agent's likeliest mode
    and at every mode of the cars in the ego's lane ahead (scoring.in_lane_ahead); the gates screen
    every mode over all of it. A less likely mode's error grows with its horizon, and a score
    replanned ten times a second compounds a small preference: for the room to a ramp car's merging
    mode 2-3 s ahead, the score took a slower candidate than the network's likeliest on 8 of 15
    ticks of one merge. The car ahead in the lane keeps all its modes: without them the hand-over at
    19 m/s behind a car that then braked (its less likely mode) ended in a collision. Over 200
    held-out episodes (100 of them the seeds it was chosen on) this took the intersections' driving
    score from 73 to 76 and the merges' from 88 to 86 (docs/benchmarks.md, "Slow blobs held to
    their axis").
    max_refine_attempts: how many candidates refinement may try before the fallback.
    escape_attempts: how many more of the candidates that passed screening refinement may try when
    every stop would collide too (a stop is no refuge from a car that drives into it: a verified
    collision-free candidate is then the safer hand-off). A candidate whose own continuations past
    its horizon both collide is passed over without a refinement and counts in neither; a tick looks
    at max_refine_attempts + escape_attempts candidates at most.
    time_budget_s: the whole tick's budget; when spent, the best verified result so far is returned; 0
    sets no wall-clock budget (max_refine_attempts still bounds the work), which makes a run
    reproducible whatever the machine's load.
    max_plan_reuse_s: how long the last verified plan may be followed (stitched and screened again)
    while no new candidate passes; the ego must be within reuse_tolerance_m and reuse_speed_tolerance
    [m/s] of it.
    road_check: "footprint" (the car's whole box stays inside the road edges: the default, what a
    real car needs), "centre" (its centre never crosses an edge: the rule of a simulator that judges
    the road by the car's centre on a lane, highway-env's) or "lane" (the centre rule, and where the
    boundaries carry the map's lanes, the centre stays on the lane nearest by distance and heading,
    as highway-env judges it); see road.py.
    lane_twins: how many of the likeliest candidates are also tried along the route lane, with their
    own distances travelled (lane_twins.py); only when a lane is given; 0: none.
    following_twin: the likeliest candidate is also tried along the route lane at the speed that
    follows the lane's leader by the intelligent driver model (lane_twins.following_twin); only when
    a lane is given.
    failsafe_period_s: the control loop's period [s], a whole number of dt: a verified plan is
    handed off only where the emergency stop branching off it this long from now runs into no agent
    the car follows (failsafe.py); 0: no such check."""

    dt: float = 0.1
    horizon_s: float = 3.0
    handoff_dt: float = 0.05
    handoff_horizon_s: float = 5.0
    longitudinal_margin_m: float = 0.5
    lateral_margin_m: float = 0.3
    min_mode_prob: float = 0.15
    min_confidence: float = 0.3
    near_distance_m: float = 2.0
    comfortable_clearance_m: float = 2.0
    clearance_horizon_s: float = 1.0
    corridor_m: float = 1.0
    max_refine_attempts: int = 3
    escape_attempts: int = 6
    time_budget_s: float = 0.08
    use_mpc: bool = True
    max_plan_reuse_s: float = 1.5
    reuse_tolerance_m: float = 0.75
    reuse_speed_tolerance: float = 1.5
    road_check: str = "footprint"
    lane_twins: int = 0
    following_twin: bool = False
    failsafe_period_s: float = 0.1
    weights: ScoreWeights = ScoreWeights()

    @property
    def steps(self) -> int:
        return int(round(self.horizon_s / self.dt))

    def validate(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (int, float)) and not isinstance(value, bool) and value < 0:
                raise ValueError(f"SafetyConfig.{f.name} must be >= 0, got {value}")
        if self.dt <= 0 or self.handoff_dt <= 0 or self.horizon_s <= 0:
            raise ValueError("SafetyConfig.dt, handoff_dt and horizon_s must be > 0")
        if self.handoff_horizon_s < self.horizon_s:
            raise ValueError("SafetyConfig.handoff_horizon_s must be >= horizon_s")
        if self.road_check not in ROAD_RULES:
            raise ValueError(f"SafetyConfig.road_check must be one of {ROAD_RULES}, got {self.road_check!r}")
        periods = self.failsafe_period_s / self.dt
        if abs(periods - round(periods)) > 1e-6 or self.failsafe_period_s >= self.handoff_horizon_s:
            raise ValueError(f"SafetyConfig.failsafe_period_s must be a whole number of dt ({self.dt} s) below "
                             f"handoff_horizon_s, got {self.failsafe_period_s}: set it to the control loop's period")
        if self.max_plan_reuse_s > self.handoff_horizon_s - self.horizon_s:
            raise ValueError("SafetyConfig.max_plan_reuse_s must leave a whole horizon_s of the reused plan: "
                             "keep it <= handoff_horizon_s - horizon_s")
