"""The planning stack: the network's output converted into the safety layer's numpy containers, and
the result handed off. This is the only place where tensors become safety inputs.

`NetworkPlanner` runs the network on a batch of one; `to_safety_inputs` turns its PlanOutput into
Candidates (every intent x mode, probability p(intent) p(mode | intent)) and PredictedAgents (the
detections above a score with their forecast modes); `screened_agents` checks the detections
against the sensor's own occupancy and adds the agents read off it (a check independent of the
learned detector); `SafePlan` holds the raw network trajectory
beside the hand-off, so that the two can be compared.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cogad.checkpoint import load_model
from cogad.data.raster import BevSpec
from cogad.model import CogAD, PlanOutput
from cogad.occupancy import merged, occupancy_agents, supported
from intent_planner.sampling import InferenceMode
from safety.handoff import Trajectory
from safety.pipeline import SafetyLayer
from safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries

DETECTION_SCORE = 0.3  # detections below this are not handed to the safety layer


def to_safety_inputs(out: PlanOutput, index: int = 0, dt: float = 0.5,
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
    # forecast headings from the displacement between steps (the motion head predicts positions)
    start = boxes[:, None, None, :2]
    prev = np.concatenate([np.broadcast_to(start, fut_xy[:, :, :1].shape), fut_xy[:, :, :-1]], 2)
    step = fut_xy - prev
    fut_yaw = np.where(np.linalg.norm(step, axis=-1) > 0.2, np.arctan2(step[..., 1], step[..., 0]), yaw[:, None, None])
    futures = np.concatenate([fut_xy, fut_yaw[..., None]], -1)
    agents = PredictedAgents(np.c_[boxes[:, :2], yaw, boxes[:, 2:4]].astype(float), scores[keep].astype(float),
                             classes.astype(int), futures, out.forecast_probs[index].detach().cpu().numpy()[keep].astype(float), dt)
    return candidates, agents


def screened_agents(predicted: PredictedAgents, raster: np.ndarray, spec: BevSpec, ego_speed: float,
                    sensor_occupancy: bool = True) -> PredictedAgents:
    """What the safety layer screens. With sensor_occupancy (the default): the network's predicted
    agents that the raster's own occupancy supports (a detection over empty road is dropped), and the
    agents read straight off that occupancy (cogad.occupancy), which the learned detector may have
    missed. Without it: the network's predicted agents as they are."""
    if not sensor_occupancy:
        return predicted
    confirmed = predicted.take(supported(predicted, raster, spec))
    return merged(confirmed, occupancy_agents(raster, spec, ego_speed, predicted.futures.shape[2], predicted.dt))


@dataclass(frozen=True)
class SafePlan:
    """raw: the network's trajectory under the inference mode (T, 2) [m], with its intent and mode;
    handoff: the safety layer's result; output: the network's whole PlanOutput (batch of one)."""

    raw: np.ndarray
    intent: int
    mode: int
    handoff: Trajectory
    network_s: float
    output: PlanOutput


class NetworkPlanner:
    """The network plus the safety layer, set up once, called once per tick."""

    def __init__(self, model: CogAD, safety: SafetyLayer | None = None, inference_mode: str = "deterministic",
                 temperature: float = 1.0, seed: int = 0, sensor_occupancy: bool = True, bev_spec: BevSpec = BevSpec()):
        model.config.check_against(bev_spec)
        self.model = model.eval()
        self.sensor_occupancy, self.bev_spec = sensor_occupancy, bev_spec
        self.safety = safety or SafetyLayer()
        self.mode = InferenceMode(inference_mode)
        self.temperature = temperature
        self.seed = seed
        self.generator = torch.Generator().manual_seed(seed)
        # the first forward pass allocates and picks kernels (~1 s); pay it here, not in the first tick
        c = self.model.config
        self.network(np.zeros((c.raster_channels, *c.raster_hw), np.float32), 2, 10.0)

    def reset(self) -> None:
        """A fresh start (a new episode): the sampling generator reseeded, the safety layer's warm
        starts forgotten."""
        self.generator = torch.Generator().manual_seed(self.seed)
        self.safety.reset()

    @classmethod
    def from_checkpoint(cls, folder: str | Path, **kwargs) -> "NetworkPlanner":
        model, _ = load_model(folder)
        return cls(model, **kwargs)

    @torch.no_grad()
    def network(self, raster: np.ndarray, command: int, speed: float) -> PlanOutput:
        """raster (C, H, W) bool or float -> PlanOutput of a batch of one."""
        x = torch.as_tensor(np.asarray(raster, dtype=np.float32))[None]
        cmd = torch.tensor([int(command)])
        ego_speed = torch.tensor([float(speed)]) if self.model.config.ego_speed_input else None
        return self.model(x, cmd, ego_speed)

    def plan(self, raster: np.ndarray, command: int, ego: EgoState, boundaries: RoadBoundaries | None = None,
             agents: PredictedAgents | None = None, previous: Trajectory | None = None,
             lane: np.ndarray | None = None) -> SafePlan:
        """One tick. agents: screen against these (e.g. the simulator's ground truth, for diagnosis)
        instead of the network's own predictions (and the sensor occupancy); previous: the last hand-off moved into this tick;
        lane: the ego lane's centre line ahead (K, 2), where a fallback stops (see SafetyLayer.plan)."""
        start = time.perf_counter()
        out = self.network(raster, command, ego.speed)
        intent, mode, traj = out.select(self.mode, self.temperature, self.generator)
        network_s = time.perf_counter() - start
        mark = time.perf_counter()
        candidates, predicted = to_safety_inputs(out)
        if agents is None:
            agents = screened_agents(predicted, raster, self.bev_spec, ego.speed, self.sensor_occupancy)
        inputs_s = time.perf_counter() - mark
        handoff = self.safety.plan(candidates, ego, agents, boundaries, previous, lane)
        handoff.timings_s["network"] = network_s
        handoff.timings_s["safety_inputs"] = inputs_s
        return SafePlan(traj[0].numpy().astype(float), int(intent[0]), int(mode[0]), handoff, network_s, out)
