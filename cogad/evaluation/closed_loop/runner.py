"""`cogad eval closed-loop`: every planner on every (scene, seed), episodes in parallel processes,
JSON per episode (atomic; finished episodes are skipped on a rerun), a summary per scene and planner.

The expert runs first on each (scene, seed): the distance it covers is the route length that the
other planners' route completion is measured against.
"""
from __future__ import annotations

import contextlib
import functools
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
from cogad.stack.inputs import to_safety_inputs
from cogad.stack.mcap_log import HandoffLog
from cogad.stack.planner import STACK_VEHICLE
from cogad.sim.scenes import SIM_DT_S
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE, HighwayEnvSimulator, Observation
from cogad.dataset.shards import write_json_atomic
from cogad.evaluation.tables import NOT_MEASURED, cell, has_unmeasured
from cogad.model.backends import network_digest, resolve_device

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
    log_mcap: str = ""  # MCAP path of the hand-off stream and the Foxglove scene, or "" for none
    time_budget_s: float = 0.0  # 0: no wall-clock budget, so that an episode is reproducible under any load
    sensor_occupancy: bool = True  # cogad-safe also screens the raster's own occupancy
    device: str = "cpu"  # where the network runs (torch's device name; an .onnx checkpoint runs in onnxruntime)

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
                              expert_drives=planner.drives_itself, sensor_spec=planner.sensor_spec)
    controller = PurePursuit(vehicle_length=HIGHWAY_ENV_VEHICLE.length)
    trace = EpisodeTrace.empty()
    timings: dict[str, list[float]] = {}
    simulator: dict[str, list[float]] = {"simulator_observe": [], "simulator_step": []}
    statuses: dict[str, int] = {}
    frames = []
    with contextlib.ExitStack() as outputs:  # the log is finished on success, dropped on an error
        log = outputs.enter_context(HandoffLog(spec.log_mcap)) if spec.log_mcap else None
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
                frames.append(_frame_image(obs, step, planner.bev_spec, obs.time_s - sim.start_time_s))
            if log is not None:
                predicted = to_safety_inputs(step.output)[1] if step.output is not None else None
                log.write(obs.time_s, step.handoff, (pose.x, pose.y, pose.yaw), step.raw, obs.truth_agents, predicted,
                          obs.boundaries, (HIGHWAY_ENV_VEHICLE.length, HIGHWAY_ENV_VEHICLE.width))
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
        # one frame per 0.1 s tick, shown for 0.1 s: the GIF plays in real time
        frames[0].save(spec.record, save_all=True, append_images=frames[1:], duration=round(1e3 * SIM_DT_S), loop=0)
    return result


GIF_PIXELS_PER_M = 3.0
GIF_LEGEND = (("ego", "ego"), ("handoff", "tracked path (hand-off)"), ("network_plan", "network plan (raw)"),
              ("agent_truth", "agents (sensor)"))


def _frame_image(obs: Observation, step, spec, elapsed_s: float):
    """One GIF frame at GIF_PIXELS_PER_M in both directions (so that distances and headings look as
    they are), forward up and left on the left: the BEV raster (drivable, lines, dashes, agents now),
    the ego's box, the tracked path and the network's own plan, in the figures' colours
    (cogad.figures.colours), a legend and the time since the planner took over."""
    from PIL import Image, ImageDraw

    from cogad.figures.colours import rgb

    r, names = obs.raster, spec.channel_names
    img = np.full((*r.shape[1:], 3), 255, np.uint8)
    for layer, kind in (("drivable", "drivable"), ("centreline", "centreline"), ("dashes_t-0.0", "divider"),
                        ("boundary", "boundary"), ("agents_t-0.0", "agent_truth")):
        img[r[names.index(layer)].astype(bool)] = rgb(kind)
    size = (int(round((spec.y_range[1] - spec.y_range[0]) * GIF_PIXELS_PER_M)),
            int(round((spec.x_range[1] - spec.x_range[0]) * GIF_PIXELS_PER_M)))
    legend_h = 14 * (len(GIF_LEGEND) + 2) + 6
    image = Image.new("RGB", (size[0], size[1] + legend_h), (255, 255, 255))
    image.paste(Image.fromarray(img).resize(size, Image.NEAREST), (0, 0))
    draw = ImageDraw.Draw(image)

    def pixel(x, y):
        return ((spec.y_range[1] - y) * GIF_PIXELS_PER_M, (spec.x_range[1] - x) * GIF_PIXELS_PER_M)

    half_l, half_w = 0.5 * HIGHWAY_ENV_VEHICLE.length, 0.5 * HIGHWAY_ENV_VEHICLE.width
    draw.rectangle([pixel(half_l, half_w), pixel(-half_l, -half_w)], outline=rgb("ego"), width=2)
    if step.path is not None:
        draw.line([pixel(x, y) for x, y in zip(step.path.x[::4], step.path.y[::4])], fill=rgb("handoff"), width=2)
    if step.raw is not None:
        draw.line([pixel(0.0, 0.0)] + [pixel(x, y) for x, y in step.raw], fill=rgb("network_plan"), width=2)
    top = size[1] + 4
    draw.text((4, top), f"t = {elapsed_s:.1f} s after hand-over", fill=(0, 0, 0))
    draw.text((4, top + 14), str(step.status), fill=(0, 0, 0))
    for k, (kind, label) in enumerate(GIF_LEGEND):
        y = top + 14 * (k + 2)
        draw.rectangle([4, y + 2, 16, y + 10], fill=rgb(kind))
        draw.text((22, y), label, fill=(0, 0, 0))
    return image


def _init_worker(threads: int) -> None:
    """Each episode process gets its share of the cores: torch's default of one thread per core in
    every process oversubscribes the machine, and its spinning threads then slow a 10 ms forward
    pass a hundredfold."""
    import torch

    torch.set_num_threads(threads)


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    from cogad import source_digest

    return source_digest()[:16]


def episode_settings(spec: "EpisodeSpec") -> dict:
    """What an episode's result depends on: its spec (but where its GIF goes), the weights it drove
    with (their sha256, for the network planners), the car and the code's version (with a digest of
    its sources, so that an edited layer is not taken for the one that drove). A recorded
    episode is reused only when these are the request's."""
    from cogad import __version__

    digest = network_digest(spec.checkpoint) if _uses_network(spec.planner) else ""
    return {"episode": _comparable_episode(asdict(spec)), "checkpoint_sha256": digest, "vehicle": asdict(STACK_VEHICLE),
            "code_version": f"{__version__}/{SCHEMA}/{_code_digest()}"}


def recorded_settings(result: dict) -> dict:
    """episode_settings() as a recorded episode file states them."""
    return {"episode": _comparable_episode(result.get("episode", {})), "checkpoint_sha256": result.get("checkpoint_sha256"),
            "vehicle": result.get("vehicle"), "code_version": result.get("code_version")}


def _uses_network(planner) -> bool:
    return str(planner).startswith("cogad")


def _comparable_episode(episode: dict) -> dict:
    """An episode spec as a dict, without what its result does not depend on: where its GIF goes,
    and the checkpoint and device of a planner that uses no network."""
    dropped = {"record", "log_mcap"} | (set() if _uses_network(episode.get("planner")) else {"checkpoint", "device"})
    return {k: v for k, v in episode.items() if k not in dropped}


def _worker(args):
    spec, reference, out_dir, force = args
    path = Path(out_dir) / "episodes" / f"{spec.name}.json"
    wanted = episode_settings(spec)
    # an episode whose GIF or log is asked for and missing is run again to write them
    outputs_present = all(Path(f).is_file() for f in (spec.record, spec.log_mcap) if f)
    if path.exists() and not force and outputs_present:
        try:
            recorded = json.loads(path.read_text())
        except ValueError:
            recorded = {}
        found = recorded_settings(recorded)
        if found == wanted:
            return recorded
        differ = sorted(k for k in wanted if found.get(k) != wanted[k])
        tqdm.write(f"{path.name}: recorded with other settings ({', '.join(differ)}); running it again")
    result = {**run_episode(spec, reference), **{k: v for k, v in wanted.items() if k != "episode"}}
    write_json_atomic(path, result)
    return result


def run(scenes, seeds, planners, checkpoint: str, out_dir: str | Path, workers: int = 2, inference_mode: str = "deterministic",
        truth_agents: bool = False, record: int = 0, progress: bool = True, time_budget_s: float = 0.0,
        sensor_occupancy: bool = True, force: bool = False, device: str = "auto",
        log_mcap: str | Path | None = None) -> dict:
    """Run every planner on every (scene, seed); returns the summary (also written to out_dir/summary.json).
    checkpoint: a checkpoint folder or an .onnx export (run through onnxruntime); device: where the
    network runs (cogad.model.backends.resolve_device); log_mcap: a folder to write each episode's
    hand-off stream and scene into, as <planner>_<scene>_<seed>.mcap (cogad.stack.mcap_log).
    record: how many (scene, seed) pairs to save as GIFs per planner. An episode already in
    out_dir/episodes is reused only when it was recorded with the same settings (episode_settings);
    force: run every episode again."""
    out_dir = Path(out_dir)
    (out_dir / "episodes").mkdir(parents=True, exist_ok=True)
    device = str(resolve_device(device))
    pairs = [(scene, seed) for scene in scenes for seed in seeds]

    def spec(planner, scene, seed, k):
        gif = str(out_dir / f"{planner}_{scene}_{seed}.gif") if k < record else ""
        log = str(Path(log_mcap) / f"{planner}_{scene}_{seed}.mcap") if log_mcap else ""
        return EpisodeSpec(planner, scene, int(seed), str(checkpoint), inference_mode, truth_agents, record=gif,
                           time_budget_s=time_budget_s, sensor_occupancy=sensor_occupancy, device=device, log_mcap=log)

    ctx = mp.get_context("spawn")
    results: list[dict] = []
    threads = max(1, (os.cpu_count() or 1) // workers)
    with ctx.Pool(workers, initializer=_init_worker, initargs=(threads,)) as pool:
        experts = [(spec("expert", s, d, k), None, out_dir, force) for k, (s, d) in enumerate(pairs)]
        expert_results = list(tqdm(pool.imap(_worker, experts), total=len(experts), desc="expert", disable=not progress))
        results += expert_results
        reference = {(r["episode"]["scene"], r["episode"]["seed"]): max(r["travelled_m"], 1.0) for r in expert_results}
        others = [(spec(p, s, d, k), reference[(s, d)], out_dir, force) for p in planners if p != "expert"
                  for k, (s, d) in enumerate(pairs)]
        results += list(tqdm(pool.imap(_worker, others), total=len(others), desc="planners", disable=not progress))
    summary = summarise(results, [p for p in planners])
    write_json_atomic(out_dir / "summary.json", {"schema": SCHEMA, "summary": summary, "episodes": results})
    return summary


METRICS = ("driving_score", "success", "route_completion", "collision", "off_road", "efficiency", "comfort",
           "nuplan_comfortable", "ttc_violation_share", "mean_speed")


def _mean_of_measured(values) -> float:
    """The mean over the episodes that measured a value; nan where none did (the tables say n/a)."""
    a = np.asarray(values, float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else float("nan")


BOOTSTRAP_RESAMPLES = 2000


def driving_score_interval(scores, level: float = 0.95) -> list[float]:
    """[low, high]: the percentile bootstrap interval of the mean driving score over episodes
    (resampled with a fixed seed, so that the same episodes give the same interval; [nan, nan]
    below two episodes). Ten episodes of a scene spread widely, and the closed loop carries tiny
    differences of a tick's inputs into other episodes: a scene's mean is read with its interval."""
    a = np.asarray(scores, float)
    a = a[np.isfinite(a)]
    if len(a) < 2:
        return [float("nan"), float("nan")]
    means = a[np.random.default_rng(0).integers(0, len(a), (BOOTSTRAP_RESAMPLES, len(a)))].mean(axis=1)
    tail = 50.0 * (1.0 - level)
    return [float(np.percentile(means, tail)), float(np.percentile(means, 100.0 - tail))]


def summarise(results: list[dict], planners) -> dict:
    table: dict = {}
    for r in results:
        key = (r["episode"]["planner"], r["episode"]["scene"])
        table.setdefault(key, []).append(r)
    summary = {}
    for (planner, scene), rows in sorted(table.items()):
        entry = {m: _mean_of_measured([x[m] for x in rows]) for m in METRICS}
        entry["episodes"] = len(rows)
        entry["driving_score_ci95"] = driving_score_interval([x["driving_score"] for x in rows])
        ticks = [x["latency_ms"]["tick"]["p99"] for x in rows if "tick" in x["latency_ms"]]
        entry["tick_p99_ms"] = float(np.max(ticks)) if ticks else float("nan")
        summary.setdefault(planner, {})[scene] = entry
    for planner, scenes in summary.items():
        rows = [x for x in results if x["episode"]["planner"] == planner]
        summary[planner]["all"] = {m: _mean_of_measured([x[m] for x in rows]) for m in METRICS}
        summary[planner]["all"]["episodes"] = len(rows)
        summary[planner]["all"]["driving_score_ci95"] = driving_score_interval([x["driving_score"] for x in rows])
    return summary


def format_summary(summary: dict) -> str:
    """The summary as a Markdown table (a blank line above it, so that it renders after a paragraph),
    each driving score with its bootstrap interval over the episodes."""
    lines = ["", "| planner | scene | episodes | DS | DS 95 % interval | success % | completion | collision % | off-road % | "
             "efficiency | comfortable windows % | nuPlan comfortable % | TTC<1.5s % |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for planner, scenes in summary.items():
        for scene, e in scenes.items():
            low, high = e.get("driving_score_ci95", [float("nan")] * 2)
            interval = f"{cell(low, '.1f')}-{cell(high, '.1f')}" if np.isfinite([low, high]).all() else NOT_MEASURED
            lines.append(f"| {planner} | {scene} | {e['episodes']} | {cell(e['driving_score'], '.1f')} | {interval} | "
                         f"{cell(e['success'], '.0f', 100)} | {cell(e['route_completion'])} | "
                         f"{cell(e['collision'], '.0f', 100)} | {cell(e['off_road'], '.0f', 100)} | "
                         f"{cell(e['efficiency'], '.0f')} | {cell(e['comfort'], '.0f', 100)} | "
                         f"{cell(e['nuplan_comfortable'], '.0f', 100)} | {cell(e['ttc_violation_share'], '.1f', 100)} |")
    if has_unmeasured(lines):
        lines += ["", f"{NOT_MEASURED}: not measured in these episodes (efficiency needs traffic within 60 m moving "
                      "faster than 0.1 m/s; the comfort figures need 2 s of driving; the interval needs two episodes)."]
    return "\n".join(lines)
