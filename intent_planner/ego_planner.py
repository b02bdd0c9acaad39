"""Intent-level planning: Q_ego = E_ego + E_cmd + E_intent (+ E_route with the route-points option,
+ E_fit with the motion-fit option), one ego query per anchor, the Ego Transformer over the ego
adapter's BEV, and the intent head that scores the anchors after the hierarchical perception (after
the cross-task instance interaction), as the paper places it."""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from cogad.intent_planner.anchors import OnlineKMeansAnchors
from cogad.perception.decoder import QueryBevDecoder
from cogad.perception.layers import mlp
from cogad.trajectory_planner.route_frame import from_ego

NUM_COMMANDS = 3
# anchors span up to ~90 m; dividing by this gives the intent encoder O(1) inputs
ANCHOR_SCALE_M = 30.0


def zero_start_mlp(inputs: int, dim: int) -> nn.Sequential:
    """inputs -> dim -> dim, its last layer zero: the embedding of an option that a fine-tune adds to
    a trained network (`ADDABLE_OPTIONS`), which then starts out planning exactly as it did."""
    layers = nn.Sequential(nn.Linear(inputs, dim), nn.GELU(), nn.Linear(dim, dim))
    nn.init.zeros_(layers[-1].weight)
    nn.init.zeros_(layers[-1].bias)
    return layers


class RoutePointsEncoder(nn.Module):
    """E_route: (B, K, 2) [m] route points, ego frame -> (B, dim), added to every ego query.

    Its last layer starts at zero, so that a network given the option by fine-tuning
    (`cogad train --init-from ... --route-points`) starts out planning exactly as it did without it."""

    def __init__(self, dim: int, points: int):
        super().__init__()
        self.points = points
        self.mlp = zero_start_mlp(points * 2, dim)

    def forward(self, route_points: torch.Tensor) -> torch.Tensor:
        if route_points.ndim != 3 or tuple(route_points.shape[1:]) != (self.points, 2):
            raise ValueError(f"route points must be (B, {self.points}, 2) [m], ego frame, got {tuple(route_points.shape)}")
        # a value-dependent check has no place in a traced graph (ONNX export); eager calls keep it
        if not torch.compiler.is_compiling() and not torch.isfinite(route_points).all():
            raise ValueError("route points hold non-finite values")
        return self.mlp(route_points.flatten(1) / ANCHOR_SCALE_M)


# E_fit reads each anchor's offset from the extrapolated motion in units of this: the anchors at
# roundabout speeds lie 2-3 m apart at 3 s, so the offsets that tell them apart are O(1)
FIT_SCALE_M = 5.0
# the extrapolation integrates the CAN-bus signals in this many steps per waypoint interval (0.1 s
# steps between the 0.5 s waypoints), fine enough for a 3 s arc at the yaw rates of a roundabout
FIT_SUBSTEPS = 5


def extrapolated_motion(ego_motion: torch.Tensor, steps: int, dt_s: float = 0.5) -> torch.Tensor:
    """The ego's waypoints (B, steps, 2) [m], ego frame, at dt_s intervals if it kept its acceleration
    (down to a standstill, never reversing) and its yaw rate: the kinematic guess that E_fit compares
    every anchor with. ego_motion (B, 3) [speed m/s, acceleration m/s^2, yaw rate rad/s]."""
    sub = dt_s / FIT_SUBSTEPS
    t = torch.arange(1, steps * FIT_SUBSTEPS + 1, device=ego_motion.device, dtype=ego_motion.dtype) * sub
    speed, accel, yaw_rate = ego_motion[:, 0:1], ego_motion[:, 1:2], ego_motion[:, 2:3]
    v = (speed + accel * (t - sub / 2)).clamp(min=0.0)  # midpoint speed of each substep
    heading = yaw_rate * (t - sub / 2)
    xy = torch.stack([(v * torch.cos(heading) * sub).cumsum(1), (v * torch.sin(heading) * sub).cumsum(1)], -1)
    return xy[:, FIT_SUBSTEPS - 1::FIT_SUBSTEPS]


class MotionFitEncoder(nn.Module):
    """E_fit: each anchor's offset from the extrapolated ego motion (B, I, T, 2) [m], in the anchors'
    frame -> (B, I, D), added to that anchor's ego query.

    Measured on the route-frame network before it (`cogad eval open-loop`, its intent baselines): its
    intent head picked the nearest anchor no more often than the anchor nearest the speed and the
    acceleration kept along the route did (0.728 against 0.732 on the test split, 0.865 against
    0.901 on the highway), and as seldom on training samples, so it was not overfitting but failing
    to compare 30 anchors with a speed it reads only through the BEV. This hands it the comparison.
    Its last layer starts at zero, so that a network given the option by fine-tuning
    (`cogad train --init-from ... --motion-fit`) starts out as it was."""

    def __init__(self, dim: int, steps: int):
        super().__init__()
        self.steps = steps
        self.mlp = zero_start_mlp(steps * 2, dim)

    def forward(self, anchors: torch.Tensor, ego_motion: torch.Tensor, route_points: torch.Tensor | None) -> torch.Tensor:
        """anchors (I, T, 2) [m] in their frame (the route's when route_points (B, K, 2) is given, else
        the ego's); ego_motion (B, 3)."""
        guess = extrapolated_motion(ego_motion.to(anchors.dtype), self.steps)
        if route_points is not None:
            guess = from_ego(guess, route_points)
        offsets = (anchors[None] - guess[:, None]) / FIT_SCALE_M  # (B, I, T, 2)
        return self.mlp(offsets.flatten(2))


@dataclass(frozen=True)
class IntentOutput:
    """ego_instances: (B, I, D) I_ego, one per intent anchor; anchors: (I, T, 2) [m] ego frame
    (detached: the planner reads them, only L_k-means moves them)."""

    ego_instances: torch.Tensor
    anchors: torch.Tensor


class IntentPlanner(nn.Module):
    """The ego queries and the Ego Transformer.

    intent_uncertainty=False is the paper's ablation: a single anchor (the mean future), hence one
    ego query and no intent head, so that only the trajectory modes carry the multi-modality.
    bev_interaction=False is the other ablation: the ego queries skip the BEV and meet only the
    instances (in the cross-task interaction that follows). route_frame: the anchors live in the route
    frame (the motion-fit option compares them with the extrapolated motion there)."""

    def __init__(self, dim: int, heads: int, layers: int, num_intents: int, steps: int,
                 intent_uncertainty: bool = True, bev_interaction: bool = True, route_points: int = 0,
                 motion_fit: bool = False, route_frame: bool = False):
        super().__init__()
        self.intent_uncertainty = intent_uncertainty
        self.bev_interaction = bev_interaction
        self.anchors = OnlineKMeansAnchors(num_intents if intent_uncertainty else 1, steps)
        self.ego_embedding = nn.Parameter(torch.randn(1, 1, dim) * 0.02)  # E_ego
        self.command_embedding = nn.Embedding(NUM_COMMANDS, dim)  # E_cmd
        self.intent_encoder = nn.Sequential(nn.Linear(steps * 2, dim), nn.GELU(), nn.Linear(dim, dim))  # E_intent from anchor points
        self.decoder = QueryBevDecoder(dim, heads, layers) if bev_interaction else None
        self.route_encoder = RoutePointsEncoder(dim, route_points) if route_points else None  # E_route
        self.motion_fit_encoder = MotionFitEncoder(dim, steps) if motion_fit else None  # E_fit
        self.route_frame = route_frame

    def forward(self, ego_bev_tokens: torch.Tensor, command: torch.Tensor,
                route_points: torch.Tensor | None = None, ego_motion: torch.Tensor | None = None) -> IntentOutput:
        """ego_bev_tokens (B, N, D); command (B,) long; route_points (B, K, 2) [m], required with the
        route-points option and refused without; ego_motion (B, 3), read only with the motion-fit
        option, which requires it."""
        anchors = self.anchors.anchors.detach()
        queries = (self.ego_embedding + self.command_embedding(command)[:, None]
                   + self.intent_encoder(anchors.flatten(1) / ANCHOR_SCALE_M)[None])  # (B, I, D)
        if self.route_encoder is not None:
            if route_points is None:
                raise ValueError("this network reads the route points (route_points_input): pass route_points (B, K, 2)")
            queries = queries + self.route_encoder(route_points)[:, None]
        elif route_points is not None:
            raise ValueError("this network reads the command alone, as the paper's; pass route_points=None")
        if self.motion_fit_encoder is not None:
            if ego_motion is None:
                raise ValueError("this network compares its anchors with the ego motion (anchor_motion_fit): pass ego_motion (B, 3)")
            queries = queries + self.motion_fit_encoder(anchors, ego_motion, route_points if self.route_frame else None)
        ego = self.decoder(queries, ego_bev_tokens) if self.decoder is not None else queries
        return IntentOutput(ego, anchors)


class IntentHead(nn.Module):
    """Intent logits (B, I) from the ego instances after the hierarchical perception (B, I, M, D).

    Each anchor's mode instances are max-pooled into one vector, and one shared head scores it. The
    paper pools the ego queries "along the anchor dimension" before its intent head; a shared score per
    anchor keeps which anchor each query stands for, where a pool over all anchors followed by a
    30-way classifier would have to relearn it. With intent_uncertainty=False there is one anchor and
    nothing to score (zeros)."""

    def __init__(self, dim: int, enabled: bool = True):
        super().__init__()
        self.score = mlp(dim, 1, out_bias=False) if enabled else None

    def forward(self, ego_instances: torch.Tensor) -> torch.Tensor:
        if self.score is None:
            return ego_instances.new_zeros(ego_instances.shape[:2])
        return self.score(ego_instances.max(dim=2).values).squeeze(-1)


def intent_grounding_loss(intent_logits: torch.Tensor, labels: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Cross-entropy of the intent head against the nearest-anchor label (B,)."""
    if valid is not None:
        if not valid.any():
            return intent_logits.sum() * 0.0
        intent_logits, labels = intent_logits[valid], labels[valid]
    return F.cross_entropy(intent_logits, labels)
