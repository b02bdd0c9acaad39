"""The CogAD network assembled from its packages: hierarchical perception, then intent-level and
trajectory-level planning (paper, Method).

    raster -> BEV encoder -> F_bev (+ the CAN-bus embedding with the ego-motion option)
      -> three adapters (agent, map, ego)
      agent adapter -> DetTransformer -> I_agent ; map adapter -> MapTransformer -> I_map
      ego adapter   -> IntentPlanner (Q_ego = E_ego + E_cmd + E_intent, Ego Transformer) -> I_ego
                       (+ E_route and E_fit with the route-points and motion-fit options)
      (I_ego, I_agent, I_map) -> CrossTaskInteraction (shared mode embeddings)
      -> intent head (scores each anchor), trajectory head (each anchor's modes), motion head
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch
from torch import nn

from cogad.model.config import ModelConfig
from cogad.intent_planner.ego_planner import IntentHead, IntentPlanner
from cogad.intent_planner.sampling import InferenceMode, select_plan
from cogad.perception.bev_encoder import BevAdapter, RasterBevEncoder, flatten_bev
from cogad.perception.detection import DetTransformer, Detections
from cogad.perception.ego_motion import EgoMotionEncoder
from cogad.perception.mapping import MapElements, MapTransformer
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M
from cogad.trajectory_planner.heads import MotionHead, TrajectoryHead
from cogad.trajectory_planner.interaction import CrossTaskInteraction
from cogad.trajectory_planner.route_frame import from_ego, to_ego


@dataclass(frozen=True)
class PlanOutput:
    """Everything the network predicts for a batch. Ego frame at t0, metres, future steps of 0.5 s.

    intent_logits: (B, I) over the intent anchors; anchors: (I, T, 2) [m], in the ego frame, or with
    the route-frame option as (along, left of) the route (`anchor_frame_futures` puts futures there).
    trajectories: (B, I, M, T, 2) [m] ego frame, every intent's M modes; mode_logits: (B, I, M).
    detections: agent boxes, headings, speeds, class logits, features (B, Q, ...).
    forecasts: (B, Q, N, T, 2) [m] each detected agent's N future modes; forecast_logits: (B, Q, N).
    map: map polylines (B, E, P, 2) [m] with class logits.
    """

    intent_logits: torch.Tensor
    anchors: torch.Tensor
    trajectories: torch.Tensor
    mode_logits: torch.Tensor
    detections: Detections
    forecasts: torch.Tensor
    forecast_logits: torch.Tensor
    map: MapElements

    @property
    def intent_probs(self) -> torch.Tensor:
        return self.intent_logits.softmax(-1)

    @property
    def mode_probs(self) -> torch.Tensor:
        """(B, I, M) probability of each mode given its intent."""
        return self.mode_logits.softmax(-1)

    @property
    def forecast_probs(self) -> torch.Tensor:
        return self.forecast_logits.softmax(-1)

    def to(self, device: torch.device | str) -> "PlanOutput":
        """Every tensor moved to device (the CPU, where the safety layer reads the output)."""
        def moved(value):
            if isinstance(value, torch.Tensor):
                return value.to(device)
            return replace(value, **{f.name: getattr(value, f.name).to(device) for f in fields(value)})
        return replace(self, **{f.name: moved(getattr(self, f.name)) for f in fields(self)})

    def select(self, mode: InferenceMode | str = InferenceMode.DETERMINISTIC, temperature: float = 1.0,
               generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(intent (B,), mode (B,), trajectory (B, T, 2)) under one of the four inference modes."""
        return select_plan(self.intent_logits, self.mode_logits, self.trajectories, mode, temperature, generator)

    def validate(self) -> None:
        b, i, m, t, _ = self.trajectories.shape
        q = self.detections.boxes.shape[1]
        n = self.forecasts.shape[2]  # motion modes: as many as the ego's, or more when the ego has one
        expected = {"intent_logits": (b, i), "anchors": (i, t, 2), "mode_logits": (b, i, m),
                    "forecasts": (b, q, n, t, 2), "forecast_logits": (b, q, n)}
        for name, shape in expected.items():
            if tuple(getattr(self, name).shape) != shape:
                raise ValueError(f"PlanOutput.{name}: expected {shape}, got {tuple(getattr(self, name).shape)}")
        for name in ("trajectories", "intent_logits", "mode_logits", "forecasts", "forecast_logits"):
            if not torch.isfinite(getattr(self, name)).all():
                raise ValueError(f"PlanOutput.{name} holds non-finite values")


# options a fine-tune may add to a trained network (`cogad train --init-from ... --route-points`), with
# the prefixes of the tensors each adds: they start from their initialisation, which leaves the
# network's output as it was (the route encoder's last layer is zero)
ADDABLE_OPTIONS = {"route_points_input": ("intent_planner.route_encoder.",),
                   "anchor_motion_fit": ("intent_planner.motion_fit_encoder.",),
                   # no tensors: the fine-tune starts from anchors clustered anew in the route frame
                   "route_frame_plans": ()}


def ego_motion_of(config: ModelConfig, batch) -> torch.Tensor | None:
    """A DrivingBatch's CAN-bus signals (B, 3) when a network of this config reads them, else None."""
    return batch.ego_state[:, :3] if config.ego_motion_input else None


def route_points_of(config: ModelConfig, batch) -> torch.Tensor | None:
    """A DrivingBatch's route points (B, K, 2) when a network of this config reads them, else None."""
    return batch.route_points if config.route_points_input else None


def anchor_frame_futures(config: ModelConfig, futures: torch.Tensor, route_points: torch.Tensor) -> torch.Tensor:
    """Ego futures (B, ..., 2) [m] in the frame the anchors live in: the route frame of each sample's
    route points (B, K, 2) with the route-frame option, else the ego frame (unchanged). What the
    K-means, the intent labels and the intent accuracy compare anchors with."""
    return from_ego(futures, route_points) if config.route_frame_plans else futures


def network_inputs(config: ModelConfig, batch) -> tuple[torch.Tensor | None, ...]:
    """The positional inputs of a network of this config on a DrivingBatch: raster, command, and the
    ego motion and route points where it reads them (None where not)."""
    return batch.raster, batch.command, ego_motion_of(config, batch), route_points_of(config, batch)


class CogAD(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        config.validate()
        self.config = config
        c = config
        extent = (tuple(c.bev_x_range), tuple(c.bev_y_range))
        self.bev_encoder = RasterBevEncoder(c.raster_channels, c.dim, c.bev_h, c.bev_w, c.bev_stages, tuple(c.raster_hw))
        self.ego_motion = EgoMotionEncoder(c.dim) if c.ego_motion_input else None
        self.agent_adapter = BevAdapter(c.dim, c.bev_adapter)
        self.map_adapter = BevAdapter(c.dim, c.bev_adapter)
        # without BEV interaction the ego queries never read the BEV, so they need no adapter
        self.ego_adapter = BevAdapter(c.dim, c.bev_adapter) if c.bev_interaction else None
        self.detector = DetTransformer(c.dim, c.heads, c.det_layers, c.agent_queries, c.agent_classes, *extent)
        self.mapper = MapTransformer(c.dim, c.heads, c.map_layers, c.map_elements, c.map_points, c.map_classes, *extent)
        self.intent_planner = IntentPlanner(c.dim, c.heads, c.ego_layers, c.num_intents, c.future_steps,
                                            c.intent_uncertainty, c.bev_interaction,
                                            len(ROUTE_POINT_DISTANCES_M) if c.route_points_input else 0,
                                            c.anchor_motion_fit, c.route_frame_plans)
        self.interaction = CrossTaskInteraction(c.dim, c.heads, c.modes, c.num_modes, c.mode_sharing,
                                                c.instance_interaction, c.bidirectional)
        self.intent_head = IntentHead(c.dim, c.intent_uncertainty)
        self.trajectory_head = TrajectoryHead(c.dim, c.future_steps, c.modes)
        self.motion_head = MotionHead(c.dim, c.future_steps, c.num_modes)

    @property
    def anchors(self):
        return self.intent_planner.anchors

    def forward(self, raster: torch.Tensor, command: torch.Tensor, ego_motion: torch.Tensor | None = None,
                route_points: torch.Tensor | None = None) -> PlanOutput:
        """raster (B, C, H, W) float in [0, 1]; command (B,) long Command; ego_motion (B, 3) [speed m/s,
        acceleration m/s^2, yaw rate rad/s], required with config.ego_motion_input and refused without;
        route_points (B, K, 2) [m] ego frame (cogad.sim.commands.ROUTE_POINT_DISTANCES_M ahead along the
        route), required with config.route_points_input and refused without."""
        c = self.config
        if raster.ndim != 4 or raster.shape[1] != c.raster_channels or tuple(raster.shape[-2:]) != tuple(c.raster_hw):
            raise ValueError(f"CogAD expects a raster (B, {c.raster_channels}, {c.raster_hw[0]}, {c.raster_hw[1]}), "
                             f"got {tuple(raster.shape)}")
        bev = self.bev_encoder(raster)
        if self.ego_motion is not None:
            if ego_motion is None:
                raise ValueError("this network reads the ego motion (ego_motion_input): pass ego_motion (B, 3)")
            bev = self.ego_motion(bev, ego_motion)
        elif ego_motion is not None:
            raise ValueError("this network is the paper's setting and reads no ego state; pass ego_motion=None")
        detections = self.detector(flatten_bev(self.agent_adapter(bev)))
        map_elements = self.mapper(flatten_bev(self.map_adapter(bev)))
        ego_bev = self.ego_adapter(bev) if self.ego_adapter is not None else bev
        intent = self.intent_planner(flatten_bev(ego_bev), command, route_points, ego_motion)
        fused = self.interaction(intent.ego_instances, detections.features, map_elements.features)
        intent_logits = self.intent_head(fused.ego)
        trajectories, mode_logits = self.trajectory_head(fused.ego, intent.anchors)
        if c.route_frame_plans:
            trajectories = to_ego(trajectories, route_points)
        # forecasts start from the detected centres, which the motion loss must not move
        forecasts, forecast_logits = self.motion_head(fused.motion, detections.boxes[..., :2].detach())
        return PlanOutput(intent_logits, intent.anchors, trajectories, mode_logits, detections, forecasts,
                          forecast_logits, map_elements)

    def ego_motion_of(self, batch) -> torch.Tensor | None:
        return ego_motion_of(self.config, batch)

    def run(self, batch) -> PlanOutput:
        """Forward on a DrivingBatch, passing the ego motion and the route points only where the config
        asks for them."""
        return self(*network_inputs(self.config, batch))

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
