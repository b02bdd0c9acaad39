"""Open-loop evaluation of the network on a dataset split, beside a constant-velocity baseline.

For every sample: the network's plan under one of the four inference modes (deterministic by
default), and two constant-velocity extrapolations along the current heading: at the true ego speed
(the fair baseline of a network given the ego motion), and at the speed read from the raster's dash
shift by a non-learned estimator (`raster_speed`; the fair baseline of the paper's setting, whose
network sees only the raster).
Both are scored under the ST-P3/VAD and the UniAD protocols (`metrics`), with intent top-1/top-3
accuracy against the nearest-anchor label, and the perception heads' matching-based scores
(`perception_scores`). The intent accuracy has baselines of its own (`kinematic_intent_hits`): how often
the anchor nearest a kinematic guess is the label, the guess being constant velocity at the true
speed (the planner above), the ego's speed, acceleration and yaw rate kept for 3 s, and for a
network planning in the route frame its speed and acceleration kept along the route. In the route
frame most anchors differ in speed alone, and there the last is the bar a network must pass.
The planners' ST-P3 scores and the intent accuracy are also given per scene (`per_scene`): the split's average hides where a network fails (a roundabout's turns, a highway's
speed). So is how each planner pulls away from a standstill (`pull_away`): a network fed its own
speed learns that a car which stands stays standing (the inertia problem of behaviour cloning,
Codevilla et al. 2019), and the split's average, with few such samples, cannot show it.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset
from tqdm import tqdm

from cogad.dataset.loader import DrivingDataset, collate_samples
from cogad.dataset.sample import EgoStateColumn
from cogad.sim.road_map import MapClass
from cogad.sim.scenes import SCENES
from cogad.evaluation.open_loop.intent import IntentAccuracy
from cogad.evaluation.open_loop.metrics import OpenLoopInputs, open_loop_metrics
from cogad.evaluation.open_loop.raster_speed import estimate_speeds
from cogad.evaluation.open_loop.perception_scores import (DET_THRESHOLDS_M, MAP_THRESHOLDS_M, ApAccumulator, chamfer,
                                                          nuscenes_average_precision)
from cogad.evaluation.tables import NOT_MEASURED, cell, has_unmeasured
from cogad.intent_planner.anchors import nearest_anchor
from cogad.intent_planner.ego_planner import extrapolated_motion
from cogad.model.backends import Network, network_device
from cogad.model.network import anchor_frame_futures, network_inputs
from cogad.stack.inputs import PLAN_DT_S, densify_plan
from cogad.stack.planner import safe_handoff
from cogad.safety.densify import DenseTrajectories
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.scoring import comfort_share
from cogad.safety.screening import agent_tracks, screen
from cogad.safety.types import EgoState

SAMPLE_DT = 0.1  # raw and refined plans are compared at these samples [s]
SCHEMA = "cogad.open_loop/6"  # the layout docs/schemas.md describes
STANDSTILL_MPS = 0.3  # [m/s] a sample whose ego is slower stands
PULL_AWAY_M = 5.0  # [m] and the expert pulls away from it when it drives at least this far in the future


def constant_velocity_plan(speed: np.ndarray, steps: int, dt: float) -> np.ndarray:
    """(N, T, 2): straight ahead at the true current speed."""
    t = np.arange(1, steps + 1) * dt
    return np.stack([speed[:, None] * t, np.zeros((len(speed), steps))], -1)


def kinematic_intent_hits(config, anchors: torch.Tensor, ego_state: torch.Tensor, route_points: torch.Tensor,
                          labels: torch.Tensor, dt: float = PLAN_DT_S) -> dict[str, np.ndarray]:
    """{name: (B,) bool} for each kinematic guess from the true ego state (B, 3+): whether the anchor
    (of anchors (I, T, 2), in the frame of a network of this ModelConfig) nearest it is the label
    (B,). The guesses: `constant_velocity`; `extrapolated_motion`, the speed, acceleration and yaw
    rate kept (what the motion-fit option compares the anchors with); and, for a route-frame network,
    `motion_along_route`, the speed and acceleration kept along the route."""
    steps = anchors.shape[1]
    speed = ego_state[:, EgoStateColumn.SPEED].double().numpy()
    guesses = {"constant_velocity": torch.from_numpy(constant_velocity_plan(speed, steps, dt)).to(anchors.dtype),
               "extrapolated_motion": extrapolated_motion(ego_state[:, :3].to(anchors.dtype), steps, dt)}
    hits = {name: (nearest_anchor(anchors, anchor_frame_futures(config, guess, route_points)) == labels).numpy()
            for name, guess in guesses.items()}
    if config.route_frame_plans:
        # along the route, where a route-frame anchor that keeps to it lies: the speed and the
        # acceleration kept, the yaw rate, which a ring's entry and exit turn over, left out
        ahead = extrapolated_motion(ego_state[:, :3].to(anchors.dtype) * torch.tensor([1.0, 1.0, 0.0], dtype=anchors.dtype),
                                    steps, dt)
        along = torch.stack([ahead[..., 0], torch.zeros_like(ahead[..., 0])], -1)
        hits["motion_along_route"] = (nearest_anchor(anchors, along) == labels).numpy()
    return hits


def feasibility(dense: DenseTrajectories) -> dict[str, float]:
    """Peak magnitudes over the horizon and the share of samples within the nuPlan bounds."""
    return {"max_accel": float(np.abs(dense.accel[:, 1:]).max()), "max_jerk": float(np.abs(dense.jerk[:, 1:]).max()),
            "max_lateral_accel": float(np.abs(dense.lateral_accel[:, 1:]).max()),
            "max_yaw_rate": float(np.abs(dense.speed[:, 1:] * dense.curvature[:, 1:]).max()),
            "max_curvature": float(np.abs(dense.curvature[:, 1:]).max()),
            "within_bounds": float(comfort_share(dense).mean())}


class _RefinedRecorder:
    """Runs the safety layer on every sample's network output and keeps what the comparison needs."""

    def __init__(self, safety: SafetyLayer, spec, sensor_occupancy: bool = True):
        self.safety, self.spec, self.sensor_occupancy = safety, spec, sensor_occupancy
        self.plans, self.statuses, self.timings = [], {}, {}
        self.feasible = {"raw": [], "refined": []}
        self.screened_hits = {"raw": [], "refined": []}

    def add(self, out, b: int, raw_xy: np.ndarray, ego_state: np.ndarray, raster: np.ndarray) -> None:
        speed, accel, yaw_rate = (float(ego_state[c]) for c in EgoStateColumn)
        ego = EgoState.from_yaw_rate(max(speed, 0.0), accel, yaw_rate)
        tick = safe_handoff(self.safety, out, raster, ego, self.spec, self.sensor_occupancy, index=b)
        h, agents = tick.handoff, tick.agents
        self.statuses[h.status.value] = self.statuses.get(h.status.value, 0) + 1
        for k, v in h.timings_s.items():
            self.timings.setdefault(k, []).append(v)
        steps = raw_xy.shape[0]
        t = np.arange(1, steps + 1) * PLAN_DT_S
        self.plans.append(np.stack([np.interp(t, h.t, h.x), np.interp(t, h.t, h.y)], -1))
        raw_dense = densify_plan(raw_xy, ego.speed, SAMPLE_DT)
        refined_dense = h.dense(raw_dense.t)
        veh = self.safety.vehicle
        for name, dense in (("raw", raw_dense), ("refined", refined_dense)):
            self.feasible[name].append(feasibility(dense))
            tracks = agent_tracks(agents, dense.t, self.safety.config.min_confidence, self.safety.config.min_mode_prob)
            self.screened_hits[name].append(bool(screen(dense, tracks, veh.length, veh.width).collides[0]))

    def summary(self) -> dict:
        return {"statuses": self.statuses,
                "feasibility": {k: {m: float(np.mean([f[m] for f in v])) for m in v[0]} for k, v in self.feasible.items() if v},
                "sensor_occupancy": self.sensor_occupancy,
                "screened_agent_collision_pct": {k: 100.0 * float(np.mean(v)) for k, v in self.screened_hits.items() if v},
                "safety_latency_ms": {k: {"median": 1e3 * float(np.median(v)), "p99": 1e3 * float(np.percentile(v, 99))}
                                      for k, v in self.timings.items()}}


@torch.no_grad()
def evaluate(model: Network, data_root: str | Path, split: str = "test", mode: str = "deterministic",
             batch_size: int = 32, max_samples: int = 0, seed: int = 0, progress: bool = True,
             safety: SafetyLayer | None = None, sensor_occupancy: bool = True) -> dict:
    """With a SafetyLayer, every sample is also refined and the refined plans are scored beside the raw
    ones; the layer screens the predicted agents and, with sensor_occupancy, the raster's own.
    model: the CogAD module on any device, or its ONNX export (cogad.model.backends)."""
    if isinstance(model, torch.nn.Module):
        model.eval()
    device = network_device(model)
    dataset = DrivingDataset(data_root, split)
    model.config.check_against(dataset.reader.bev_spec)
    indices = list(range(len(dataset) if not max_samples else min(max_samples, len(dataset))))
    loader = DataLoader(Subset(dataset, indices), batch_size=batch_size, collate_fn=collate_samples)
    generator = torch.Generator().manual_seed(seed)
    plans, truth = [], {k: [] for k in ("ego_future", "ego_future_mask", "agents", "agent_future", "agent_future_mask", "speed",
                                        "scene")}
    intent_top1, has_future = [], []
    baseline_top1 = {}  # {name: [(B,) bool]}, the baselines kinematic_intent_hits gives this network
    raster_speeds, raster_speed_found = [], []
    intent = IntentAccuracy()
    det_ap = ApAccumulator(DET_THRESHOLDS_M, nuscenes_average_precision)
    map_ap = {c: ApAccumulator(MAP_THRESHOLDS_M) for c in MapClass}
    refined = _RefinedRecorder(safety, dataset.reader.bev_spec, sensor_occupancy) if safety is not None else None
    network_ms = []
    started = time.perf_counter()
    for batch in tqdm(loader, desc=f"open-loop {split}", disable=not progress):
        t0 = time.perf_counter()
        out = model(*(None if x is None else x.to(device) for x in network_inputs(model.config, batch))).to("cpu")
        network_ms.append(1e3 * (time.perf_counter() - t0) / batch.batch_size)
        _, _, plan = out.select(mode, generator=generator)
        plans.append(plan.numpy())
        if refined is not None:
            for b in range(batch.batch_size):
                refined.add(out, b, plan[b].numpy().astype(float), batch.ego_state[b].numpy(), batch.raster[b].numpy())
        speeds, found = estimate_speeds(batch.raster.numpy() > 0.5, dataset.reader.bev_spec)
        raster_speeds.append(speeds)
        raster_speed_found.append(found)
        for key in truth:
            truth[key].append((batch.ego_state[:, EgoStateColumn.SPEED] if key == "speed" else getattr(batch, key)).numpy())
        labels = nearest_anchor(out.anchors, anchor_frame_futures(model.config, batch.ego_future[..., :2], batch.route_points),
                                batch.ego_future_mask)
        future = batch.ego_future_mask.any(-1)
        intent_top1.append(intent.add(out.intent_logits, labels, future).numpy())
        for name, hits in kinematic_intent_hits(model.config, out.anchors, batch.ego_state, batch.route_points,
                                                labels).items():
            baseline_top1.setdefault(name, []).append(hits)
        has_future.append(future.numpy())
        det_scores, boxes = out.detections.scores.numpy(), out.detections.boxes.numpy()
        map_probs = out.map.logits.softmax(-1).numpy()
        map_pts = out.map.points.numpy()
        for b in range(batch.batch_size):
            gt = batch.agents[b][batch.agents_mask[b]].numpy()
            det_ap.add(np.linalg.norm(boxes[b, :, None, :2] - gt[None, :, :2], axis=-1), det_scores[b])
            for cls in MapClass:
                keep = (batch.map_mask[b] & (batch.map_classes[b] == cls)).numpy()
                gt_lines = batch.map_points[b].numpy()[keep]
                map_ap[cls].add(chamfer(map_pts[b], gt_lines), map_probs[b, :, cls])
    seconds = time.perf_counter() - started
    arrays = {k: np.concatenate(v) for k, v in truth.items()}
    plan = np.concatenate(plans)
    steps, dt = plan.shape[1], PLAN_DT_S
    baseline = constant_velocity_plan(arrays["speed"], steps, dt)
    estimated, found = np.concatenate(raster_speeds), np.concatenate(raster_speed_found)
    raster_baseline = constant_velocity_plan(estimated, steps, dt)
    result = {"schema": SCHEMA, "split": split, "samples": int(len(plan)), "inference_mode": mode,
              "seconds": seconds, "planners": {},
              "raster_speed": {"mean_abs_error_mps": float(np.abs(estimated - arrays["speed"])[found].mean())
                               if found.any() else float("nan"),
                               "samples_without_dashes": int((~found).sum())}}
    planners = [("cogad", plan), ("constant_velocity", baseline), ("constant_velocity_raster_speed", raster_baseline)]
    if refined is not None:
        planners.insert(1, ("cogad_refined", np.stack(refined.plans)))
        result["refinement"] = refined.summary()
    result["network_ms_per_sample_batched"] = float(np.median(network_ms))
    for name, p in planners:
        result["planners"][name] = open_loop_metrics(_inputs(p, arrays))
    counted = np.concatenate(has_future)
    baseline_hits = {name: np.concatenate(hits) for name, hits in baseline_top1.items()}
    result["per_scene"] = per_scene_scores(planners, arrays, np.concatenate(intent_top1), counted, baseline_hits)
    result["pull_away"] = pull_away_scores(planners, arrays)
    result["intent"] = intent.result()
    result["intent"]["baselines_top1"] = {name: float(hits[counted].mean()) if counted.any() else float("nan")
                                          for name, hits in baseline_hits.items()}
    result["detection"] = det_ap.result()
    per_class = {cls.name.lower(): map_ap[cls].result() for cls in MapClass}
    result["map"] = {"per_class": per_class,
                     "mAP": float(np.nanmean([v["mAP"] for v in per_class.values()]))}
    return result


def _inputs(plan: np.ndarray, arrays: dict, keep: np.ndarray | None = None) -> OpenLoopInputs:
    """The metrics' inputs of a plan (N, T, 2) against the split's ground truth (its samples `keep`)."""
    keep = slice(None) if keep is None else keep
    return OpenLoopInputs(plan[keep], arrays["ego_future"][keep], arrays["ego_future_mask"][keep], arrays["agents"][keep],
                          arrays["agent_future"][keep], arrays["agent_future_mask"][keep])


def per_scene_scores(planners: list[tuple[str, np.ndarray]], arrays: dict, intent_top1: np.ndarray,
                     has_future: np.ndarray, baseline_hits: dict[str, np.ndarray] | None = None) -> dict:
    """{scene: {samples, intent_top1, intent_baselines_top1, planners: {name: ST-P3 scores}}} for every
    scene of the split, with the same metrics as the split's own (samples without any future count for
    no intent). baseline_hits: {name: (N,) bool} whether the anchor nearest each kinematic guess is
    the label."""
    names = list(SCENES)
    out = {}
    for index in np.unique(arrays["scene"]):
        keep = arrays["scene"] == index
        counted = keep & has_future
        out[names[int(index)]] = {
            "samples": int(keep.sum()),
            "intent_top1": float(intent_top1[counted].mean()) if counted.any() else float("nan"),
            "intent_baselines_top1": {name: float(hits[counted].mean()) if counted.any() else float("nan")
                                      for name, hits in (baseline_hits or {}).items()},
            "planners": {name: open_loop_metrics(_inputs(plan, arrays, keep), ("stp3",))["stp3"]
                         for name, plan in planners}}
    return out


def pull_away_scores(planners: list[tuple[str, np.ndarray]], arrays: dict) -> dict:
    """{samples, expert_m, planners: {name: {planned_m, endpoint_error_m}}} on the samples whose ego
    stands (below STANDSTILL_MPS) and whose expert then drives at least PULL_AWAY_M by the end of a
    complete future: the medians of the distance driven by then, the expert's and each planner's,
    and the mean distance between their end points (each planner's L2 at the last step)."""
    complete = arrays["ego_future_mask"].all(-1)
    expert = np.linalg.norm(arrays["ego_future"][:, -1, :2], axis=-1)
    keep = complete & (arrays["speed"] < STANDSTILL_MPS) & (expert >= PULL_AWAY_M)
    if not keep.any():
        nan = float("nan")
        return {"samples": 0, "expert_m": nan,
                "planners": {name: {"planned_m": nan, "endpoint_error_m": nan} for name, _ in planners}}
    truth = arrays["ego_future"][keep, -1, :2]
    out = {"samples": int(keep.sum()), "expert_m": float(np.median(expert[keep])), "planners": {}}
    for name, plan in planners:
        end = plan[keep, -1, :2]
        out["planners"][name] = {"planned_m": float(np.median(np.linalg.norm(end, axis=-1))),
                                 "endpoint_error_m": float(np.linalg.norm(end - truth, axis=-1).mean())}
    return out


def format_pull_away(result: dict) -> list[str]:
    """The pull-away table: how far each planner drives off from a standstill where the expert does."""
    r = result.get("pull_away")
    if not r:
        return []
    head = (f"from a standstill (< {STANDSTILL_MPS} m/s) where the expert pulls away (>= {PULL_AWAY_M:.0f} m by the "
            f"future's end): {r['samples']} samples, the expert drives {cell(r['expert_m'], '.1f')} m (median)")
    lines = [head, "", "| planner | driven by the end, median [m] | end-point error, mean [m] |", "|---|---|---|"]
    for name, m in r["planners"].items():
        lines.append(f"| {name} | {cell(m['planned_m'], '.1f')} | {cell(m['endpoint_error_m'], '.2f')} |")
    return lines + [""]


def format_per_scene(result: dict) -> list[str]:
    """The per-scene table: L2 at 3 s (ST-P3) of each planner, the network's ratio to constant velocity
    at the true speed, and the intent accuracy."""
    scenes = result.get("per_scene", {})
    if not scenes:
        return []
    names = list(next(iter(scenes.values()))["planners"])
    baselines = list(next(iter(scenes.values())).get("intent_baselines_top1", {}))
    lines = ["per scene (ST-P3/VAD protocol, L2 at 3 s [m])", "",
             "| scene | samples | " + " | ".join(names) + " | cogad / constant_velocity | intent top-1 |"
             + "".join(f" intent top-1 of {b}'s nearest anchor |" for b in baselines),
             "|---" * (len(names) + 4 + len(baselines)) + "|"]
    for scene, r in scenes.items():
        l2 = {name: r["planners"][name]["l2_m"]["3s"] for name in names}
        ratio = l2["cogad"] / l2["constant_velocity"] if l2.get("constant_velocity") else float("nan")
        lines.append(f"| {scene} | {r['samples']} | " + " | ".join(cell(l2[n], ".3f") for n in names)
                     + f" | {cell(ratio, '.2f')} | {cell(r['intent_top1'], '.3f')} |"
                     + "".join(f" {cell(r['intent_baselines_top1'][b], '.3f')} |" for b in baselines))
    return lines + [""]


def format_table(result: dict) -> str:
    """The result as Markdown: a table per protocol, the refinement table and a list of the rest, each
    block set apart by blank lines so that every table renders."""
    lines = [f"open-loop, split {result['split']}, {result['samples']} samples, inference {result['inference_mode']}", ""]
    for protocol, title in (("stp3", "ST-P3/VAD protocol (mean over the first k s)"), ("uniad", "UniAD protocol (value at k s)")):
        lines += [title, "", "| planner | L2 1s | L2 2s | L2 3s | L2 avg | coll 1s % | coll 2s % | coll 3s % | coll avg % |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name, metrics in result["planners"].items():
            m = metrics[protocol]
            l2, col = m["l2_m"], m["collision_pct"]
            lines.append(f"| {name} | " + " | ".join(cell(l2[k], ".3f") for k in ("1s", "2s", "3s", "avg")) + " | "
                         + " | ".join(cell(col[k]) for k in ("1s", "2s", "3s", "avg")) + " |")
        lines.append("")
    lines += format_per_scene(result)
    lines += format_pull_away(result)
    if "refinement" in result:
        r = result["refinement"]
        screened = "the network's predicted agents" + (" and the sensor occupancy" if r.get("sensor_occupancy") else "")
        lines.append("raw vs refined: feasibility (mean over samples of the peaks over 3 s) and collisions with what the "
                     f"safety layer screens ({screened})")
        lines += ["", "| plan | max accel | max jerk | max lat accel | max yaw rate | max curvature | within nuPlan bounds % | "
                  "collides with screened agents % |", "|---|---|---|---|---|---|---|---|"]
        for name, f in r["feasibility"].items():
            lines.append(f"| {name} | {cell(f['max_accel'])} | {cell(f['max_jerk'])} | {cell(f['max_lateral_accel'])} | "
                         f"{cell(f['max_yaw_rate'], '.3f')} | {cell(f['max_curvature'], '.4f')} | "
                         f"{cell(f['within_bounds'], '.1f', 100)} | "
                         f"{cell(r['screened_agent_collision_pct'].get(name))} |")
        if has_unmeasured(lines):
            lines += ["", f"{NOT_MEASURED}: no sample gave a value (for example no screened agent)."]
        lines += ["", "- safety statuses: " + ", ".join(f"{k} {v}" for k, v in r["statuses"].items()),
                  "- safety latency (median / p99 ms): " + ", ".join(
                      f"{k} {v['median']:.1f} / {v['p99']:.1f}" for k, v in r["safety_latency_ms"].items())]
    lines.append("")
    if "raster_speed" in result:
        rs = result["raster_speed"]
        lines.append(f"- constant_velocity_raster_speed: the speed read from the dash shift, mean error "
                     f"{cell(rs['mean_abs_error_mps'])} m/s ({rs['samples_without_dashes']} samples without dashes "
                     f"take the split's median)")
    i = result["intent"]
    lines.append(f"- intent accuracy (nearest-anchor label): top-1 {cell(i['top1'], '.3f')}, top-3 {cell(i['top3'], '.3f')}"
                 + "".join(f"; the anchor nearest {name} {cell(v, '.3f')}" for name, v in i.get("baselines_top1", {}).items()))
    d = result["detection"]
    lines.append("- detection AP (centre distance): " + ", ".join(f"{k} {cell(v, '.3f')}" for k, v in d.items()))
    lines.append(f"- map mAP (Chamfer, 0.5/1.0/1.5 m): {cell(result['map']['mAP'], '.3f')} ("
                 + ", ".join(f"{k} {cell(v['mAP'], '.3f')}" for k, v in result["map"]["per_class"].items()) + ")")
    return "\n".join(lines)
