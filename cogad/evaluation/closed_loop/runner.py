"""`cogad eval closed-loop`: every planner on every (scene, seed), episodes in parallel processes,
JSON per episode (atomic; finished episodes are skipped on a rerun), a summary per scene and planner.

The expert runs first on each (scene, seed): the distance it covers is the route length that the
other planners' route completion is measured against.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cogad.evaluation.closed_loop.controller import PurePursuit
from cogad.evaluation.closed_loop.metrics import EpisodeTrace, episode_scores
from cogad.evaluation.closed_loop.planners import PLANNER_BUILDERS, PLANNERS, Planner
from cogad.safety.types import BoxColumn
from cogad.stack.planner import STACK_VEHICLE
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE, HighwayEnvSimulator, Observation
from cogad.dataset.shards import write_json_atomic

SCHEMA = "cogad.closed_loop/1"


@dataclass(frozen=True)
class EpisodeSpec:
    planner: str
    scene: str
    seed: int
    checkpoint: str
    inference_mode: str = "deterministic"
    truth_agents: bool = False
    density: float = 1.0
    record: str = ""  # GIF path, or "" for none
    time_budget_s: float = 0.0  # 0: no wall-clock budget, so that an episode is reproducible under any load
    sensor_occupancy: bool = True  # cogad-safe also screens the raster's own occupancy

    @property
    def name(self) -> str:
        return f"{self.planner}_{self.scene}_{self.seed}"


def make_planner(spec: EpisodeSpec) -> Planner:
    if spec.planner not in PLANNER_BUILDERS:
        raise ValueError(f"unknown planner {spec.planner!r}; choose from {PLANNERS}")
    return PLANNER_BUILDERS[spec.planner](spec)


def _ttc(obs: Observation) -> float:
    """Time to collision with the vehicle ahead in the ego's lane (inf when none closes in)."""
    boxes, fut = obs.truth_agents.boxes, obs.truth_agents.futures
    if len(boxes) == 0:
        return float("inf")
    x, y = boxes[:, BoxColumn.X], boxes[:, BoxColumn.Y]
    ahead = (x > 0) & (np.abs(y) < 2.0)
    if not ahead.any():
        return float("inf")
    k = np.flatnonzero(ahead)[np.argmin(x[ahead])]
    agent_speed = float(np.hypot(*(fut[k, 0, 0, :2] - boxes[k, :2]))) / obs.truth_agents.dt
    gap = x[k] - 0.5 * (boxes[k, BoxColumn.LENGTH] + HIGHWAY_ENV_VEHICLE.length)
    closing = obs.ego.speed - agent_speed
    return float(max(gap, 0.0) / closing) if closing > 0.1 else float("inf")


def run_episode(spec: EpisodeSpec, reference_distance_m: float | None = None, max_ticks: int | None = None,
                tick_timings: dict[str, list[float]] | None = None) -> dict:
    """One episode. max_ticks cuts it short (a benchmark's sample); tick_timings, when given, receives
    every tick's stage times [s] (what latency_ms summarises) and the simulator's own, under
    `simulator_observe` and `simulator_step`."""
    planner = make_planner(spec)
    sim = HighwayEnvSimulator(spec.scene, spec.seed, spec.density, spec=planner.bev_spec,
                              expert_drives=planner.drives_itself)
    controller = PurePursuit(vehicle_length=HIGHWAY_ENV_VEHICLE.length)
    trace = EpisodeTrace.empty()
    timings: dict[str, list[float]] = {}
    simulator: dict[str, list[float]] = {"simulator_observe": [], "simulator_step": []}
    statuses: dict[str, int] = {}
    frames = []
    while not (sim.done or sim.crashed or sim.off_road) and (max_ticks is None or len(trace.x) < max_ticks):
        start = time.perf_counter()
        obs = sim.observe()
        simulator["simulator_observe"].append(time.perf_counter() - start)
        pose = sim.pose()
        trace.x.append(pose.x)
        trace.y.append(pose.y)
        trace.yaw.append(pose.yaw)
        trace.speed.append(pose.speed)
        others = [float(v.speed) for v in sim.others() if hasattr(v, "speed") and np.hypot(*(np.asarray(v.position) - sim.ego.position)) < 60]
        trace.traffic_speed.append(float(np.mean(others)) if others else float("nan"))
        trace.ttc_s.append(_ttc(obs))
        start = time.perf_counter()
        step = planner.plan(obs)
        statuses[step.status] = statuses.get(step.status, 0) + 1
        tick_s = dict(step.timings_s)  # the step is frozen: its timings are copied, not written into
        if step.path is not None:
            c_start = time.perf_counter()
            accel, steering = controller.control(step.path, obs.ego)
            tick_s["controller"] = time.perf_counter() - c_start
        else:
            accel, steering = 0.0, 0.0
        tick_s["tick"] = time.perf_counter() - start
        for name, value in tick_s.items():
            timings.setdefault(name, []).append(float(value))
        if spec.record:
            frames.append(_frame_image(obs, step))
        start = time.perf_counter()
        sim.step(accel, steering)
        simulator["simulator_step"].append(time.perf_counter() - start)
    collided, off_road = sim.crashed, sim.off_road and not sim.crashed
    sim.close()
    if tick_timings is not None:
        for name, values in (timings | simulator).items():
            tick_timings.setdefault(name, []).extend(values)
    result = {"schema": SCHEMA, "episode": asdict(spec), "duration_s": sim.time_s - sim.start_time_s,
              "statuses": statuses, "vehicle": asdict(STACK_VEHICLE),
              "latency_ms": {k: {"median": 1e3 * float(np.median(v)), "p99": 1e3 * float(np.percentile(v, 99))}
                             for k, v in timings.items()},
              **episode_scores(trace, collided, off_road, reference_distance_m)}
    if spec.record and frames:
        frames[0].save(spec.record, save_all=True, append_images=frames[1:], duration=100, loop=0)
    return result


def _frame_image(obs: Observation, step):
    """One GIF frame: the BEV raster (drivable grey, lines white, agents orange) and the tracked path."""
    from PIL import Image, ImageDraw

    r = obs.raster
    h, w = r.shape[1:]
    img = np.zeros((h, w, 3), np.uint8)
    img[r[0]] = (60, 60, 60)
    img[r[1] | r[2]] = (200, 200, 200)
    img[r[-1]] = (255, 140, 0)
    image = Image.fromarray(img).resize((w * 3, h * 3), Image.NEAREST)
    draw = ImageDraw.Draw(image)
    cx, cy = w * 1.5, h * 1.5  # the ego sits at the raster's centre; 60 m x 30 m over the image
    scale_x, scale_y = h * 3 / 60.0, w * 3 / 30.0
    draw.rectangle([cx - 1.0 * scale_y, cy - 2.5 * scale_x, cx + 1.0 * scale_y, cy + 2.5 * scale_x], outline=(0, 200, 0))
    if step.path is not None:
        pts = [(cx - y * scale_y, cy - x * scale_x) for x, y in zip(step.path.x[::4], step.path.y[::4])]
        draw.line(pts, fill=(255, 0, 0), width=2)
    if step.raw is not None:
        pts = [(cx - y * scale_y, cy - x * scale_x) for x, y in step.raw]
        draw.line([(cx, cy)] + pts, fill=(80, 120, 255), width=1)
    draw.text((4, 4), f"{step.status} t={obs.time_s:.1f}s", fill=(255, 255, 255))
    return image


def _init_worker(threads: int) -> None:
    """Each episode process gets its share of the cores: torch's default of one thread per core in
    every process oversubscribes the machine, and its spinning threads then slow a 10 ms forward
    pass a hundredfold."""
    import torch

    torch.set_num_threads(threads)


def _worker(args):
    spec, reference, out_dir = args
    path = Path(out_dir) / "episodes" / f"{spec.name}.json"
    if path.exists():
        return json.loads(path.read_text())
    result = run_episode(spec, reference)
    write_json_atomic(path, result)
    return result


def run(scenes, seeds, planners, checkpoint: str, out_dir: str | Path, workers: int = 2, inference_mode: str = "deterministic",
        truth_agents: bool = False, record: int = 0, progress: bool = True, time_budget_s: float = 0.0,
        sensor_occupancy: bool = True) -> dict:
    """Run every planner on every (scene, seed); returns the summary (also written to out_dir/summary.json).
    record: how many (scene, seed) pairs to save as GIFs per planner."""
    out_dir = Path(out_dir)
    (out_dir / "episodes").mkdir(parents=True, exist_ok=True)
    pairs = [(scene, seed) for scene in scenes for seed in seeds]

    def spec(planner, scene, seed, k):
        gif = str(out_dir / f"{planner}_{scene}_{seed}.gif") if k < record else ""
        return EpisodeSpec(planner, scene, int(seed), str(checkpoint), inference_mode, truth_agents, record=gif,
                           time_budget_s=time_budget_s, sensor_occupancy=sensor_occupancy)

    ctx = mp.get_context("spawn")
    results: list[dict] = []
    threads = max(1, (os.cpu_count() or 1) // workers)
    with ctx.Pool(workers, initializer=_init_worker, initargs=(threads,)) as pool:
        experts = [(spec("expert", s, d, k), None, out_dir) for k, (s, d) in enumerate(pairs)]
        expert_results = list(tqdm(pool.imap(_worker, experts), total=len(experts), desc="expert", disable=not progress))
        results += expert_results
        reference = {(r["episode"]["scene"], r["episode"]["seed"]): max(r["travelled_m"], 1.0) for r in expert_results}
        others = [(spec(p, s, d, k), reference[(s, d)], out_dir) for p in planners if p != "expert"
                  for k, (s, d) in enumerate(pairs)]
        results += list(tqdm(pool.imap(_worker, others), total=len(others), desc="planners", disable=not progress))
    summary = summarise(results, [p for p in planners])
    write_json_atomic(out_dir / "summary.json", {"schema": SCHEMA, "summary": summary, "episodes": results})
    return summary


METRICS = ("driving_score", "success", "route_completion", "collision", "off_road", "efficiency", "comfort",
           "ttc_violation_share", "mean_speed")


def summarise(results: list[dict], planners) -> dict:
    table: dict = {}
    for r in results:
        key = (r["episode"]["planner"], r["episode"]["scene"])
        table.setdefault(key, []).append(r)
    summary = {}
    for (planner, scene), rows in sorted(table.items()):
        entry = {m: float(np.nanmean([float(x[m]) for x in rows])) for m in METRICS}
        entry["episodes"] = len(rows)
        ticks = [x["latency_ms"]["tick"]["p99"] for x in rows if "tick" in x["latency_ms"]]
        entry["tick_p99_ms"] = float(np.max(ticks)) if ticks else float("nan")
        summary.setdefault(planner, {})[scene] = entry
    for planner, scenes in summary.items():
        rows = [x for x in results if x["episode"]["planner"] == planner]
        summary[planner]["all"] = {m: float(np.nanmean([float(x[m]) for x in rows])) for m in METRICS}
        summary[planner]["all"]["episodes"] = len(rows)
    return summary


def format_summary(summary: dict) -> str:
    lines = ["| planner | scene | episodes | DS | success % | completion | collision % | off-road % | efficiency | comfort % | TTC<1.5s % |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for planner, scenes in summary.items():
        for scene, e in scenes.items():
            lines.append(f"| {planner} | {scene} | {e['episodes']} | {e['driving_score']:.1f} | {100 * e['success']:.0f} | "
                         f"{e['route_completion']:.2f} | {100 * e['collision']:.0f} | {100 * e['off_road']:.0f} | "
                         f"{e['efficiency']:.0f} | {100 * e['comfort']:.0f} | {100 * e['ttc_violation_share']:.1f} |")
    return "\n".join(lines)
