"""The training objective: 2.0 map + 2.0 det + 0.2 motion + 1.0 (intent, WTA regression, WTA
classification, constraints) + 1.0 k-means, the paper's weights."""
from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from cogad.dataset.loader import DrivingBatch
from cogad.sim.road_map import MapClass
from cogad.model.network import CogAD, PlanOutput, anchor_frame_futures
from cogad.intent_planner.ego_planner import intent_grounding_loss
from cogad.perception.detection import detection_loss
from cogad.perception.mapping import map_loss
from cogad.trajectory_planner.constraints import agent_collision_loss, boundary_loss, lane_direction_loss
from cogad.trajectory_planner.wta import winner_takes_all


# an anchor within this RMS distance [m] of the recorded future is a neighbour of the true intent
NEIGHBOUR_ANCHOR_M = 3.0


@dataclass(frozen=True)
class LossWeights:
    map: float = 2.0
    det: float = 2.0
    motion: float = 0.2
    intent: float = 1.0
    plan_reg: float = 1.0
    plan_cls: float = 1.0
    constraint: float = 1.0
    kmeans: float = 1.0
    # inside the constraint term, VAD's relative weights
    collision: float = 1.0
    boundary: float = 1.0
    direction: float = 0.5


@dataclass(frozen=True)
class LossTerms:
    """Each unweighted term (scalar tensors) and the weighted total that is optimised."""

    total: torch.Tensor
    map: torch.Tensor
    det: torch.Tensor
    motion: torch.Tensor
    intent: torch.Tensor
    plan_reg: torch.Tensor
    plan_cls: torch.Tensor
    constraint: torch.Tensor
    kmeans: torch.Tensor

    def scalars(self) -> dict[str, float]:
        """Plain floats for logging."""
        return {f.name: float(getattr(self, f.name).detach()) for f in fields(self)}


def _resample_points(points: torch.Tensor, count: int) -> torch.Tensor:
    """(B, E, P, 2) polylines -> (B, E, count, 2), keeping both ends (the data's points are evenly spaced)."""
    if points.shape[2] == count:
        return points
    index = torch.linspace(0, points.shape[2] - 1, count, device=points.device).round().long()
    return points[:, :, index]


def _motion_loss(out: PlanOutput, batch: DrivingBatch, matches) -> torch.Tensor:
    """WTA over each matched agent's forecast modes, as displacements from its own centre (so the
    detection error does not count as a motion error)."""
    pred, logits, target, mask = [], [], [], []
    centres = out.detections.boxes[..., :2].detach()
    for b, (qi, ti) in enumerate(matches):
        if len(qi) == 0:
            continue
        pred.append(out.forecasts[b, qi] - centres[b, qi][:, None, None])
        logits.append(out.forecast_logits[b, qi])
        target.append(batch.agent_future[b, ti, :, :2] - batch.agents[b, ti, None, :2])
        mask.append(batch.agent_future_mask[b, ti])
    if not pred:
        return out.forecasts.sum() * 0.0 + out.forecast_logits.sum() * 0.0
    reg, cls, _ = winner_takes_all(torch.cat(pred), torch.cat(logits), torch.cat(target), torch.cat(mask))
    return reg + cls


def _constraint_loss(out: PlanOutput, plans: torch.Tensor, weights: LossWeights) -> torch.Tensor:
    """VAD's three constraints on plans (B, N, T, 2) against the network's own detached perception."""
    det_scores = out.detections.scores.detach()
    top_mode = out.forecast_logits.detach().argmax(-1)  # (B, Q)
    agent_paths = torch.take_along_dim(out.forecasts.detach(), top_mode[..., None, None, None], dim=2).squeeze(2)
    map_probs = out.map.logits.detach().softmax(-1)
    map_class = map_probs[..., :-1].argmax(-1)
    confident_map = (1.0 - map_probs[..., -1]) >= 0.5
    points = out.map.points.detach()
    boundary = confident_map & (map_class == MapClass.BOUNDARY)
    lanes = confident_map & (map_class != MapClass.BOUNDARY)  # dividers and centrelines give the direction
    return (weights.collision * agent_collision_loss(plans, agent_paths, det_scores)
            + weights.boundary * boundary_loss(plans, points, boundary)
            + weights.direction * lane_direction_loss(plans, points, lanes))


def _plan_wta(out: PlanOutput, batch_index: torch.Tensor, intent: torch.Tensor, future: torch.Tensor,
              future_mask: torch.Tensor, weight: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Winner-takes-all over the modes of one intent per sample (B,); weight (B,) scales each sample."""
    reg, cls, _ = winner_takes_all(out.trajectories[batch_index, intent], out.mode_logits[batch_index, intent],
                                   future, future_mask, weight)
    return reg, cls


def compute_losses(model: CogAD, out: PlanOutput, batch: DrivingBatch, weights: LossWeights = LossWeights()) -> LossTerms:
    cfg = model.config
    det, det_matches = detection_loss(out.detections, batch.agents, batch.agents_mask)
    map_points = _resample_points(batch.map_points, cfg.map_points)
    mapping, _ = map_loss(out.map, map_points, batch.map_classes, batch.map_mask)
    motion = _motion_loss(out, batch, det_matches)

    future, future_mask = batch.ego_future[..., :2], batch.ego_future_mask
    has_future = future_mask.any(-1)
    # the anchors' own frame (the route's with the route-frame option); the plans are regressed in the ego frame
    anchor_future = anchor_frame_futures(cfg, future, batch.route_points)
    kmeans, labels = model.anchors.kmeans_loss(anchor_future[has_future], future_mask[has_future])
    intent_label = torch.zeros_like(batch.command)
    intent_label[has_future] = labels
    intent = intent_grounding_loss(out.intent_logits, intent_label, has_future) if cfg.intent_uncertainty \
        else out.intent_logits.sum() * 0.0

    # WTA among the modes of the ground-truth intent (the anchor nearest to the future), as the paper
    # trains the trajectory level conditioned on the grounded intent; and among the modes of each of
    # the plan_topk intents the network ranks highest whose anchor is a neighbour of the future
    # (within NEIGHBOUR_ANCHOR_M of it), so that when the intent head picks a neighbouring anchor, as
    # it mostly does when it errs, that anchor's plan has learnt to reach the true future. Measured
    # after half an epoch without it: the plan of the intent that won was no better than its bare
    # anchor (2.9 m average error against 0.96 m for the ground-truth intent's plan). Regressing
    # every top-ranked intent instead (far anchors included) made the plan loss 50 m and stalled.
    batch_index = torch.arange(batch.batch_size, device=future.device)
    gt_intent_modes = out.trajectories[batch_index, intent_label]  # (B, M, T, 2)
    plan_reg, plan_cls = _plan_wta(out, batch_index, intent_label, future, future_mask)
    topk = min(cfg.plan_topk, out.intent_logits.shape[1] - 1) if cfg.intent_uncertainty else 0
    if topk > 0:
        ranked = out.intent_logits.detach().topk(topk, dim=1).indices  # (B, k)
        with torch.no_grad():
            anchor_error = model.anchors.distances(anchor_future, future_mask).sqrt()  # (B, I) RMS [m]
        for k in range(topk):
            # the ground truth is counted already; far anchors are other intents, not confusions
            near = (ranked[:, k] != intent_label) & (anchor_error.gather(1, ranked[:, k:k + 1])[:, 0] <= NEIGHBOUR_ANCHOR_M)
            reg_k, cls_k = _plan_wta(out, batch_index, ranked[:, k], future, future_mask, near.to(future.dtype))
            plan_reg, plan_cls = plan_reg + reg_k, plan_cls + cls_k
    # constraints on every mode of the grounded intent, so that no candidate learns to collide
    constraint = _constraint_loss(out, gt_intent_modes, weights)
    total = (weights.map * mapping + weights.det * det + weights.motion * motion + weights.intent * intent
             + weights.plan_reg * plan_reg + weights.plan_cls * plan_cls + weights.constraint * constraint
             + weights.kmeans * kmeans)
    return LossTerms(total, mapping, det, motion, intent, plan_reg, plan_cls, constraint, kmeans)
