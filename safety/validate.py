"""Step 1: make the inputs usable, never by forgetting what they say; never raise.

A candidate that cannot be used is dropped with a reason: it is only a proposal. An agent is
evidence that something is there, so it is never dropped while its position is known:
  - a size that is not finite, not positive or beyond any road user becomes the largest size of its
    class (MAX_CLASS_SIZE_M);
  - a heading that is not finite becomes a square box as wide as the box's diagonal (any heading);
  - a forecast pose that is not finite or out of range is replaced by the last usable pose of that
    mode, or by the agent standing still;
  - a confidence or mode probability that is not a number in [0, 1] becomes 1 (screened).
Classes are the caller's labels and pass through; only a size repair reads them.
Each repair is a reason `agent_<j>_<what>`. What cannot be repaired makes the world unknown, and the
pipeline then stops (`world_unusable`): an agent without a usable position, an agents array of the
wrong shape, or a forecast time step that is not a positive number. So is a candidate time step,
which leaves no candidate to follow (the candidates are dropped, the last plan or the stop follows).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cogad.safety.types import BoxColumn, Candidates, PoseColumn, PredictedAgents

# beyond this the numbers are not a trajectory of a road vehicle over a few seconds
MAX_ABS_COORD_M = 1e4
# the largest road user of each class the callers use (0 vehicle: an articulated lorry or bus of the
# EU's 18.75 m x 2.55 m limits, rounded up; 1 static obstacle: a broken-down lorry, the same)
MAX_CLASS_SIZE_M = {0: (19.0, 2.6), 1: (19.0, 2.6)}
MAX_AGENT_SIZE_M = 100.0  # a length or width beyond this is not a road user


@dataclass(frozen=True)
class ValidatedInputs:
    """Usable candidates and agents, and what was done to make them so.

    candidate_index: (N',) indices of the kept candidates in the caller's array; dropped_candidates:
    {index: reason}; agent_index: (A',) indices of the kept agents (every agent with a usable
    position); repaired_agents: {index: reasons}; world_unusable: the reason the agents cannot be
    trusted at all ('' when they can); problems: every reason, for the hand-off; twin_of: {index of
    a lane twin (numbered on from the caller's candidates): the caller's index of its source}
    (lane_twins); following_twin: the number of the twin that follows the lane's leader."""

    candidates: Candidates
    candidate_index: np.ndarray
    dropped_candidates: dict[int, str]
    agents: PredictedAgents
    agent_index: np.ndarray
    repaired_agents: dict[int, tuple[str, ...]]
    world_unusable: str
    problems: list[str]
    twin_of: dict[int, int] = field(default_factory=dict)
    following_twin: int = -1  # the number of the following twin among them (lane_twins), -1: none


CANDIDATE_REASONS = ("non_finite_waypoints", "waypoints_out_of_range", "bad_probability")


def _candidate_reasons(way: np.ndarray, prob: np.ndarray) -> np.ndarray:
    """(N,) for each candidate the index of the first of CANDIDATE_REASONS that drops it, or -1 (one
    pass over all candidates: a tick has hundreds)."""
    finite = np.isfinite(way).all(axis=(1, 2))
    with np.errstate(invalid="ignore"):
        in_range = np.where(finite, np.abs(np.where(np.isfinite(way), way, 0.0)).max(axis=(1, 2), initial=0.0)
                            <= MAX_ABS_COORD_M, False)
        good_prob = np.isfinite(prob) & (prob >= 0)
    return np.select([~finite, ~in_range, ~good_prob], [0, 1, 2], -1)


def _usable_dt(dt) -> float | None:
    try:
        value = float(dt)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) and value > 0 else None


def validate_candidates(candidates: Candidates) -> tuple[Candidates, np.ndarray, dict[int, str], list[str]]:
    problems: list[str] = []
    try:
        way = np.asarray(candidates.waypoints, dtype=float)
    except (TypeError, ValueError):
        way = np.zeros((0, 1, 2))
        problems.append("candidates_unreadable")
    if way.ndim != 3 or way.shape[-1] != 2 or way.shape[1] < 1:
        problems.append(f"candidates_bad_shape:{tuple(way.shape)}")
        way = np.zeros((0, 1, 2))
    n = way.shape[0]
    dt = _usable_dt(getattr(candidates, "dt", None))
    if dt is None and n:
        problems.append(f"candidates_dt_unusable:{getattr(candidates, 'dt', None)!r}")
        return Candidates(np.zeros((0, way.shape[1], 2)), np.zeros(0), np.zeros(0, int), np.zeros(0, int)), \
            np.zeros(0, int), {i: "dt_unusable" for i in range(n)}, problems
    prob = np.asarray(candidates.probabilities, dtype=float).reshape(-1)
    if prob.shape != (n,):
        problems.append("candidate_probabilities_bad_shape")
        prob = np.full(n, 1.0 / max(n, 1))
    intent = np.asarray(candidates.intent_ids).reshape(-1)
    mode = np.asarray(candidates.mode_ids).reshape(-1)
    if intent.shape != (n,) or mode.shape != (n,):
        problems.append("candidate_ids_bad_shape")
        intent, mode = np.arange(n), np.zeros(n, int)
    reasons = _candidate_reasons(way, prob)
    dropped = {int(i): CANDIDATE_REASONS[reasons[i]] for i in np.flatnonzero(reasons >= 0)}
    keep = np.flatnonzero(reasons < 0).astype(int)
    kept = Candidates(way[keep], prob[keep], intent[keep].astype(int), mode[keep].astype(int), dt or 0.5)
    return kept, keep, dropped, problems


def _usable_poses(future: np.ndarray) -> np.ndarray:
    """(..., K, T) whether each forecast pose is finite and within range."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(future).all(-1) & (np.abs(future[..., :2]).max(-1) <= MAX_ABS_COORD_M)


def _repair_forecast(box: np.ndarray, future: np.ndarray) -> tuple[np.ndarray, bool]:
    """Each mode's unusable poses replaced by its last usable one (or the pose now)."""
    usable = _usable_poses(future)
    if usable.all():
        return future, False
    fixed = future.copy()
    for k in range(future.shape[0]):
        last = box[:len(PoseColumn)]  # x, y, yaw now
        for step in range(future.shape[1]):
            if usable[k, step]:
                last = fixed[k, step]
            else:
                fixed[k, step] = last
    return fixed, True


def validate_agents(agents) -> tuple[PredictedAgents, np.ndarray, dict[int, tuple[str, ...]], str, list[str]]:
    """(usable agents, their indices, repairs, world_unusable reason, problems)."""
    try:
        boxes = np.asarray(agents.boxes, dtype=float)
        fut = np.asarray(agents.futures, dtype=float)
        conf = np.asarray(agents.confidence, dtype=float).reshape(-1)
        mprob = np.asarray(agents.mode_probs, dtype=float)
        raw_classes = np.asarray(agents.classes).reshape(-1)
        dt = _usable_dt(agents.dt)
    except (AttributeError, TypeError, ValueError) as exc:
        return PredictedAgents.empty(), np.zeros(0, int), {}, f"agents_unreadable:{type(exc).__name__}", []
    a = boxes.shape[0] if boxes.ndim == 2 and boxes.shape[1] == len(BoxColumn) else -1
    if not (a >= 0 and fut.ndim == 4 and fut.shape[0] == a and fut.shape[-1] == len(PoseColumn)
            and mprob.shape == fut.shape[:2] and conf.shape == (a,)):
        shapes = f"boxes {boxes.shape}, futures {fut.shape}, mode_probs {mprob.shape}, confidence {conf.shape}"
        return PredictedAgents.empty(), np.zeros(0, int), {}, f"agents_bad_shape:{shapes}", []
    if a == 0:
        return PredictedAgents.empty(fut.shape[1] or 6, fut.shape[2] or 6, dt or 0.5), np.zeros(0, int), {}, "", []
    if dt is None:
        return PredictedAgents.empty(), np.zeros(0, int), {}, f"agents_dt_unusable:{agents.dt!r}", []
    boxes, fut, mprob, conf = boxes.copy(), fut.copy(), mprob.copy(), conf.copy()  # the caller's arrays stay as given
    try:
        classes = raw_classes.astype(float) if raw_classes.shape == (a,) else np.zeros(a)
    except (TypeError, ValueError):
        classes = np.zeros(a)
    classes = np.where(np.isfinite(classes), classes, -1.0)  # an unreadable label: no class the table knows
    repairs: dict[int, tuple[str, ...]] = {}
    unusable = []
    # every check in one pass over all agents; only the agents that fail one go through the repairs
    with np.errstate(invalid="ignore"):
        position_ok = np.isfinite(boxes[:, :2]).all(1) & (np.abs(boxes[:, :2]).max(1) <= MAX_ABS_COORD_M)
        sizes = boxes[:, [BoxColumn.LENGTH, BoxColumn.WIDTH]]
        size_ok = (np.isfinite(sizes) & (sizes > 0) & (sizes <= MAX_AGENT_SIZE_M)).all(1)
        heading_ok = np.isfinite(boxes[:, BoxColumn.YAW])
        confidence_ok = np.isfinite(conf) & (conf >= 0.0) & (conf <= 1.0)
        mode_ok = np.isfinite(mprob) & (mprob >= 0.0) & (mprob <= 1.0)  # (A, K)
    fine = position_ok & size_ok & heading_ok & _usable_poses(fut).all(axis=(1, 2)) & confidence_ok & mode_ok.all(1)
    for j in np.flatnonzero(~fine).tolist():
        done: list[str] = []
        if not position_ok[j]:
            unusable.append(j)
            continue
        if not size_ok[j]:
            # a class the table does not know (the caller's own labels) takes the largest of all
            known = int(classes[j]) in MAX_CLASS_SIZE_M
            size = MAX_CLASS_SIZE_M[int(classes[j])] if known else max(MAX_CLASS_SIZE_M.values())
            boxes[j, BoxColumn.LENGTH], boxes[j, BoxColumn.WIDTH] = size
            done.append("size_unusable_largest_of_class")
        if not heading_ok[j]:
            side = float(np.hypot(boxes[j, BoxColumn.LENGTH], boxes[j, BoxColumn.WIDTH]))
            boxes[j, BoxColumn.YAW], boxes[j, BoxColumn.LENGTH], boxes[j, BoxColumn.WIDTH] = 0.0, side, side
            fut[j, ..., PoseColumn.YAW] = np.where(np.isfinite(fut[j, ..., PoseColumn.YAW]), fut[j, ..., PoseColumn.YAW], 0.0)
            done.append("heading_unusable_square_box")
        fut[j], repaired = _repair_forecast(boxes[j], fut[j])
        if repaired:
            done.append("forecast_unusable_held")
        if not confidence_ok[j]:
            conf[j] = 1.0
            done.append("confidence_unusable_taken_as_1")
        bad_modes = ~mode_ok[j]
        if bad_modes.any():
            mprob[j, bad_modes] = 1.0
            done.append("mode_probability_unusable_taken_as_1")
        if done:
            repairs[j] = tuple(done)
    problems = [f"agent_{j}_{what}" for j, whats in repairs.items() for what in whats]
    world = f"agents_without_position:{','.join(map(str, unusable))}" if unusable else ""
    keep = np.array([j for j in range(a) if j not in unusable], dtype=int)
    kept = PredictedAgents(boxes[keep], conf[keep], classes[keep].astype(int), fut[keep], mprob[keep], dt)
    return kept, keep, repairs, world, problems


def validate_inputs(candidates: Candidates, agents: PredictedAgents) -> ValidatedInputs:
    """Usable inputs and the reasons for every change (see the module docstring)."""
    kept_c, keep_c, dropped_c, problems = validate_candidates(candidates)
    kept_a, keep_a, repaired, world, agent_problems = validate_agents(agents)
    problems = problems + agent_problems + ([f"world_unusable:{world}"] if world else [])
    return ValidatedInputs(kept_c, keep_c, dropped_c, kept_a, keep_a, repaired, world, problems)


def usable_lane(lane) -> tuple[np.ndarray | None, list[str]]:
    """The route lane's centre line as (K >= 2, 2) finite points [m], or None with the reason it cannot
    be used: the layer then plans as without one (no lane twins, no route terms in the score, stops
    along the current path) and says so, rather than ignoring it silently."""
    if lane is None:
        return None, []
    try:
        points = np.asarray(lane, float)
    except (TypeError, ValueError):
        return None, ["lane_unusable:not_numbers"]
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        return None, [f"lane_unusable:shape_{'x'.join(str(n) for n in points.shape)}_not_Kx2"]
    if not np.isfinite(points).all():
        return None, ["lane_unusable:not_finite"]
    return points, []
