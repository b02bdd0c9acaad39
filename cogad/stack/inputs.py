"""The network's output as the safety layer's numpy containers: the only place where tensors become
safety inputs. Candidates are every intent x mode, with probability p(intent) p(mode | intent);
predicted agents are the detections above a score with their forecast modes."""
from __future__ import annotations

import numpy as np

from cogad.model.network import PlanOutput
from cogad.perception.columns import DetectionBoxColumn
from cogad.safety.densify import DenseTrajectories, densify, headings_from_velocity
from cogad.safety.types import Candidates, PredictedAgents

DETECTION_SCORE = 0.3  # detections below this are not handed to the safety layer
PLAN_DT_S = 0.5  # the network's waypoint period [s]
PLAN_HORIZON_S = 3.0  # the network's planning horizon [s]


def densify_plan(xy: np.ndarray, speed: float, dt: float) -> DenseTrajectories:
    """One network plan (T, 2) [m] at PLAN_DT_S, densified from the current speed to dt over the
    plan's horizon (the safety layer's step 2, as a batch of one)."""
    return densify(np.asarray(xy)[None], PLAN_DT_S, speed, dt, PLAN_HORIZON_S)


# a forecast step shorter than this (2 m/s over 0.5 s) says little about where a car points: a slow
# car keeps its heading, and the direction of a short regressed displacement is mostly its noise
# (measured at a junction: forecast headings of waiting cars swinging 0.3 rad a step)
HEADING_MIN_STEP_M = 1.0


def forecast_headings(centre: np.ndarray, yaw: np.ndarray, future_xy: np.ndarray) -> np.ndarray:
    """(A, M, T) headings of forecast positions future_xy (A, M, T, 2) of agents at centre (A, 2)
    with heading yaw (A,): the direction of each step of at least HEADING_MIN_STEP_M, else the
    heading before it (the box's for the first step); a step against the heading (a forecast that
    backs up) is read as the car keeping its heading, since a box turned by half a turn is the same
    box (the densified candidates' rule, cogad.safety.densify.headings_from_velocity, per step)."""
    a, m, t = future_xy.shape[:3]
    start = np.broadcast_to(np.asarray(centre, float)[:, None, None], (a, m, 1, 2))
    step = np.diff(np.concatenate([start, future_xy], 2), axis=2).reshape(a * m, t, 2)
    headings = headings_from_velocity(step[..., 0], step[..., 1], np.linalg.norm(step, axis=-1),
                                      np.repeat(np.asarray(yaw, float), m), hold_below=HEADING_MIN_STEP_M)
    return headings.reshape(a, m, t)


def to_safety_inputs(out: PlanOutput, index: int = 0, dt: float = PLAN_DT_S,
                     detection_score: float = DETECTION_SCORE) -> tuple[Candidates, PredictedAgents]:
    """Candidates and predicted agents of sample `index` of a PlanOutput."""
    traj = out.trajectories[index].detach().cpu().numpy().astype(float)  # (I, M, T, 2)
    candidates = Candidates.from_grid(traj, out.intent_probs[index].detach().cpu().numpy(),
                                      out.mode_probs[index].detach().cpu().numpy(), dt)
    det = out.detections
    scores = det.scores[index].detach().cpu().numpy()
    keep = np.flatnonzero(scores >= detection_score)
    boxes = det.boxes[index].detach().cpu().numpy()[keep]
    yaw = det.yaw[index].detach().cpu().numpy()[keep]
    classes = det.logits[index, :, :-1].argmax(-1).detach().cpu().numpy()[keep]
    fut_xy = out.forecasts[index].detach().cpu().numpy()[keep].astype(float)  # (A, M, T, 2)
    fut_yaw = forecast_headings(boxes[:, :2], yaw, fut_xy)
    futures = np.concatenate([fut_xy, fut_yaw[..., None]], -1)
    d = DetectionBoxColumn
    agents = PredictedAgents(np.c_[boxes[:, [d.X, d.Y]], yaw, boxes[:, [d.LENGTH, d.WIDTH]]].astype(float),  # BoxColumn order
                             scores[keep].astype(float),
                             classes.astype(int), futures, out.forecast_probs[index].detach().cpu().numpy()[keep].astype(float), dt)
    candidates.validate()
    agents.validate()
    return candidates, agents
