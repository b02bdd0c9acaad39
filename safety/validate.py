"""Step 1: drop candidates and agents that cannot be used, each with a reason; never raise."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cogad.safety.types import BoxColumn, Candidates, PredictedAgents

# beyond this the numbers are not a trajectory of a road vehicle over a few seconds
MAX_ABS_COORD_M = 1e4


@dataclass(frozen=True)
class ValidatedInputs:
    """Usable candidates and agents, and why each dropped one was dropped.

    candidate_index: (N',) indices of the kept candidates in the caller's array; dropped_candidates:
    {index: reason}; likewise for agents."""

    candidates: Candidates
    candidate_index: np.ndarray
    dropped_candidates: dict[int, str]
    agents: PredictedAgents
    agent_index: np.ndarray
    dropped_agents: dict[int, str]
    problems: list[str]


def _candidate_reason(way: np.ndarray, prob: float) -> str | None:
    if not np.isfinite(way).all():
        return "non_finite_waypoints"
    if np.abs(way).max(initial=0.0) > MAX_ABS_COORD_M:
        return "waypoints_out_of_range"
    if not np.isfinite(prob) or prob < 0:
        return "bad_probability"
    return None


def validate_inputs(candidates: Candidates, agents: PredictedAgents, steps: int | None = None) -> ValidatedInputs:
    """Check shapes and values; anything unusable is dropped with a reason, not raised."""
    problems: list[str] = []
    way = np.asarray(candidates.waypoints, dtype=float)
    if way.ndim != 3 or way.shape[-1] != 2 or (steps is not None and way.shape[0] and way.shape[1] < 1):
        problems.append(f"candidates_bad_shape:{tuple(way.shape)}")
        way = np.zeros((0, max(steps or 1, 1), 2))
    n = way.shape[0]
    prob = np.asarray(candidates.probabilities, dtype=float).reshape(-1)
    if prob.shape != (n,):
        problems.append("candidate_probabilities_bad_shape")
        prob = np.full(n, 1.0 / max(n, 1))
    intent = np.asarray(candidates.intent_ids).reshape(-1)
    mode = np.asarray(candidates.mode_ids).reshape(-1)
    if intent.shape != (n,) or mode.shape != (n,):
        problems.append("candidate_ids_bad_shape")
        intent, mode = np.arange(n), np.zeros(n, int)
    dropped_c, keep_c = {}, []
    for i in range(n):
        reason = _candidate_reason(way[i], prob[i])
        if reason:
            dropped_c[i] = reason
        else:
            keep_c.append(i)
    keep_c = np.asarray(keep_c, dtype=int)
    dt = float(candidates.dt) if np.isfinite(candidates.dt) and candidates.dt > 0 else 0.5
    kept_candidates = Candidates(way[keep_c], prob[keep_c], intent[keep_c].astype(int), mode[keep_c].astype(int), dt)

    boxes = np.asarray(agents.boxes, dtype=float)
    fut = np.asarray(agents.futures, dtype=float)
    a = boxes.shape[0] if boxes.ndim == 2 and boxes.shape[1] == 5 else -1
    shapes_ok = (a >= 0 and fut.ndim == 4 and fut.shape[0] == a and fut.shape[-1] == 3
                 and np.asarray(agents.mode_probs).shape == fut.shape[:2]
                 and np.asarray(agents.confidence).reshape(-1).shape == (a,))
    if not shapes_ok:
        problems.append("agents_bad_shape: all agents dropped")
        kept_agents = PredictedAgents.empty()
        return ValidatedInputs(kept_candidates, keep_c, dropped_c, kept_agents, np.zeros(0, int), {}, problems)
    conf = np.asarray(agents.confidence, dtype=float).reshape(-1)
    mprob = np.asarray(agents.mode_probs, dtype=float).copy()
    classes = np.asarray(agents.classes).reshape(-1) if np.asarray(agents.classes).size == a else np.zeros(a, int)
    dropped_a, keep_a = {}, []
    fut = fut.copy()
    for j in range(a):
        if np.isfinite(boxes[j]).all() and not np.isfinite(fut[j]).all():
            # a seen agent with a broken forecast is still there: screen it as standing still
            fut[j] = boxes[j, :BoxColumn.LENGTH]  # the pose now: x, y, yaw
            mprob[j] = 1.0 / max(mprob.shape[1], 1)
            problems.append(f"agent_{j}_forecast_not_finite_held_static")
        if not np.isfinite(boxes[j]).all():
            dropped_a[j] = "non_finite_agent"
        elif np.abs(fut[j][..., :2]).max(initial=0.0) > MAX_ABS_COORD_M or np.abs(boxes[j, :2]).max() > MAX_ABS_COORD_M:
            dropped_a[j] = "agent_out_of_range"
        elif not (0 < boxes[j, BoxColumn.LENGTH] < 100 and 0 < boxes[j, BoxColumn.WIDTH] < 100):
            dropped_a[j] = "bad_agent_size"
        elif not (np.isfinite(conf[j]) and np.isfinite(mprob[j]).all()):
            dropped_a[j] = "bad_agent_probabilities"
        else:
            keep_a.append(j)
    keep_a = np.asarray(keep_a, dtype=int)
    adt = float(agents.dt) if np.isfinite(agents.dt) and agents.dt > 0 else 0.5
    kept_agents = PredictedAgents(boxes[keep_a], np.clip(conf[keep_a], 0, 1), classes[keep_a], fut[keep_a],
                                  np.clip(mprob[keep_a], 0, 1), adt)
    return ValidatedInputs(kept_candidates, keep_c, dropped_c, kept_agents, keep_a, dropped_a, problems)
