"""The sensor's agents (cogad.stack.occupancy) against where the simulator's cars really went.

Each scene is driven by the expert; every `stride` ticks the raster's blobs are read, each matched to
the simulator's car under it (within MATCH_M), and forecast two ways:
- the reference: straight constant velocity, the ego's motion taken out as straight travel;
- the stack's: along the map's lanes (cogad.stack.lane_following), the ego's motion taken out with
  its odometry at each history frame (Observation.ego_history).
The episode then runs on, and each forecast is scored against the car's own positions 0.5 ... 3 s
later: the velocity error now, minADE and minFDE over the forecast's modes (those of nonzero
probability), the FDE of the measured-speed mode alone, and the miss rate (minFDE over MISS_M, the
Argoverse threshold). The time one occupancy_agents call takes is reported for both.
"""
from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cogad.sim.frames import ego_to_world, from_highway_env
from cogad.sim.raster import BevSpec
from cogad.sim.simulator import HighwayEnvSimulator
from cogad.stack.lane_following import LaneGraph
from cogad.stack.occupancy import blob_motions, occupancy_agents

MATCH_M = 1.0  # a blob's centre this close to a car's is that car
MISS_M = 2.0  # minFDE over this is a miss (Argoverse's miss rate)
STEPS, DT = 6, 0.5
TICK_S = 0.1


def _episode(scene: str, seed: int, stride: int, max_ticks: int, rows: dict, timings: dict) -> None:
    spec = BevSpec()
    sim = HighwayEnvSimulator(scene, seed, spec=spec, expert_drives=True)
    tracks: dict[int, dict[int, np.ndarray]] = {}  # car -> tick -> world position
    pending = []  # (tick, car, {setting: (modes (K, T, 2) world, probabilities, velocity error)})
    ahead = int(round(STEPS * DT / TICK_S))
    for tick in range(max_ticks + ahead):
        if sim.done or sim.crashed:
            break
        cars = [v for v in sim.others() if hasattr(v, "speed")]
        for car in cars:
            tracks.setdefault(id(car), {})[tick] = from_highway_env(np.asarray(car.position, float))
        if tick < max_ticks and tick % stride == 0:
            obs = sim.observe()
            settings = {}
            for name, with_map in (("straight", False), ("lanes + odometry", True)):
                start = time.perf_counter()  # the lane graph is built each tick, as the planners do
                lanes, history = (LaneGraph.from_centrelines(obs.lanes), obs.ego_history) if with_map else (None, None)
                agents = occupancy_agents(obs.raster, spec, obs.ego.speed, STEPS, DT, lanes, history)
                timings[name].append(time.perf_counter() - start)
                blobs = blob_motions(obs.raster, spec, obs.ego.speed, history)
                settings[name] = (agents, blobs)
            truth = obs.truth_agents
            for k in range(settings["straight"][0].count):
                centre = settings["straight"][0].boxes[k, :2]
                gaps = np.linalg.norm(truth.boxes[:, :2] - centre, axis=1) if truth.count else np.array([np.inf])
                if gaps.min() > MATCH_M:
                    continue
                origin = (obs.pose.x, obs.pose.y)
                world_centre = ego_to_world(centre, origin, obs.pose.yaw)
                car = min(cars, key=lambda v: np.linalg.norm(tracks[id(v)][tick] - world_centre))
                if np.linalg.norm(tracks[id(car)][tick] - world_centre) > MATCH_M:
                    continue
                truth_velocity = (truth.futures[int(np.argmin(gaps)), 0, 0, :2] - truth.boxes[int(np.argmin(gaps)), :2]) / truth.dt
                entry = {}
                for name, (agents, blobs) in settings.items():
                    entry[name] = (ego_to_world(agents.futures[k, :, :, :2], origin, obs.pose.yaw), agents.mode_probs[k],
                                   float(np.linalg.norm(blobs[k]["velocity"] - truth_velocity)))
                pending.append((tick, id(car), entry))
        sim.step(0.0, 0.0)
    sim.close()
    for tick, car, entry in pending:
        future = [tracks[car].get(tick + (i + 1) * int(round(DT / TICK_S))) for i in range(STEPS)]
        if any(p is None for p in future):
            continue  # the car left the road network or the episode ended first
        future = np.array(future)
        for name, (modes, probs, velocity_error) in entry.items():
            kept = modes[probs > 0]
            ade = np.linalg.norm(kept - future[None], axis=-1).mean(axis=1)
            fde = np.linalg.norm(kept[:, -1] - future[-1], axis=-1)
            rows[scene][name].append((velocity_error, ade.min(), fde.min(), float(np.linalg.norm(modes[0, -1] - future[-1])),
                                      len(kept)))


def run(scenes=("highway", "merge", "roundabout", "intersection", "exit"), seeds=(2_000_000, 2_000_001),
        stride: int = 5, max_ticks: int = 100, markdown: str | None = None) -> dict:
    rows = {scene: {"straight": [], "lanes + odometry": []} for scene in scenes}
    timings = {"straight": [], "lanes + odometry": []}
    jobs = [(scene, seed) for scene in scenes for seed in seeds]
    for scene, seed in tqdm(jobs, desc="episodes"):
        _episode(scene, seed, stride, max_ticks, rows, timings)
    lines = [
        f"machine: {platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores, "
        f"Python {platform.python_version()}; seeds {', '.join(map(str, seeds))}, a forecast every {stride} ticks",
        "",
        "| scene | forecasts | setting | velocity error p50 / p90 [m/s] | minADE [m] | minFDE [m] | FDE of the measured-speed mode [m] | miss rate (minFDE > 2 m) | modes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for scene in scenes:
        for name, values in rows[scene].items():
            if not values:
                continue
            a = np.array(values)
            lines.append(f"| {scene} | {len(a)} | {name} | {np.percentile(a[:, 0], 50):.2f} / {np.percentile(a[:, 0], 90):.2f} | "
                         f"{a[:, 1].mean():.2f} | {a[:, 2].mean():.2f} | {a[:, 3].mean():.2f} | {100 * (a[:, 2] > MISS_M).mean():.0f} % | "
                         f"{a[:, 4].mean():.1f} |")
    lines.append("")
    for name, values in timings.items():
        lines.append(f"occupancy_agents, {name}: median {1e3 * np.median(values):.2f} ms, p99 {1e3 * np.percentile(values, 99):.2f} ms "
                     f"({len(values)} calls)")
    text = "\n".join(lines)
    print(text)
    if markdown:
        Path(markdown).write_text(text + "\n")
    return rows
